"""Skeleton mappings beyond the built-in names: the CMU files with the original ASF bone names
(cmu-asf), spellings matched regardless of case, ``auto``, and mapping files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from glamr_core import corpus as C
from glamr_core.bvh import parse_bvh
from glamr_core.corpus.mappings import choose_mapping, load_mapping
from glamr_core.errors import ConfigError, InputDataError
from tests.core.test_corpus import TEST_REST, cmu_bvh_text

ASF = {"Hips": "root", "LowerBack": "lowerback", "Spine": "upperback", "Spine1": "thorax",
       "Neck": "lowerneck", "Neck1": "upperneck", "Head": "head"}  # fmt: skip
for s, c in (("Left", "l"), ("Right", "r")):
    ASF.update({f"{c.upper()}HipJoint": f"{c}hipjoint", f"{s}UpLeg": f"{c}femur",
                f"{s}Leg": f"{c}tibia", f"{s}Foot": f"{c}foot", f"{s}ToeBase": f"{c}toes",
                f"{s}Shoulder": f"{c}clavicle", f"{s}Arm": f"{c}humerus",
                f"{s}ForeArm": f"{c}radius", f"{s}Hand": f"{c}wrist",
                f"{s}FingerBase": f"{c}hand", f"{s}HandIndex1": f"{c}fingers",
                f"{c.upper()}Thumb": f"{c}thumb"})  # fmt: skip


def _renamed(text: str, names: dict[str, str]) -> str:
    return re.sub(r"\b(ROOT|JOINT) (\w+)", lambda m: f"{m[1]} {names.get(m[2], m[2])}", text)


def test_asf_named_cmu_files_retarget_as_the_cgspeed_ones() -> None:
    text = cmu_bvh_text(61)
    ref = C.retarget(parse_bvh(text), C.CMU_MAPPING, TEST_REST, scale_to_body=False)
    asf = parse_bvh(_renamed(text, ASF))
    with pytest.raises(InputDataError):
        C.retarget(asf, C.CMU_MAPPING, TEST_REST, scale_to_body=False)  # the old refusal
    m = choose_mapping("auto", asf.skeleton.names)
    assert m.name == "cmu-asf"
    got = C.retarget(asf, m, TEST_REST, scale_to_body=False)
    np.testing.assert_allclose(got.body_pose, ref.body_pose, atol=1e-9)
    np.testing.assert_allclose(got.root_position, ref.root_position, atol=1e-9)
    # mixed spellings of the same bones (LowerBack / lowerback, Hips / root) fit as well
    mixed = parse_bvh(_renamed(text, {**ASF, "Hips": "Hips", "LowerBack": "LowerBack"}))
    assert choose_mapping("cmu-asf", mixed.skeleton.names).joints["spine1"] == "LowerBack"


def test_a_mapping_file_is_used_and_bad_ones_are_refused(tmp_path: Path) -> None:
    text = cmu_bvh_text(31)
    ref = C.retarget(parse_bvh(text), C.CMU_MAPPING, TEST_REST, scale_to_body=False)
    odd = {n: f"J_{n}" for n in ASF}  # a naming no built-in mapping knows
    bvh = parse_bvh(_renamed(text, odd))
    with pytest.raises(InputDataError, match=r"no skeleton mapping fits.*J_Hips"):
        choose_mapping("auto", bvh.skeleton.names)
    spec = {"name": "mine", "metres_per_unit": C.CMU_MAPPING.metres_per_unit,
            "joints": {k: odd[v] for k, v in C.CMU_MAPPING.joints.items()}}  # fmt: skip
    f = tmp_path / "mine.json"
    f.write_text(json.dumps(spec))
    m = choose_mapping(str(f), bvh.skeleton.names)
    assert m.name == "mine"
    got = C.retarget(bvh, m, TEST_REST, scale_to_body=False)
    np.testing.assert_allclose(got.body_pose, ref.body_pose, atol=1e-9)
    y = tmp_path / "m.yaml"
    y.write_text("joints: {pelvis: Hips}\nbogus: 1\n")
    with pytest.raises(ConfigError, match="unknown fields"):
        load_mapping(y)
    y.write_text("joints: {pelvis_x: Hips}\n")
    with pytest.raises(ConfigError, match="no SMPL joint"):
        load_mapping(y)
    with pytest.raises(ConfigError, match="unknown skeleton"):
        choose_mapping("nosuch", bvh.skeleton.names)
