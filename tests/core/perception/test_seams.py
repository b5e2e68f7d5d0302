"""Stage I's seams (glamr_core.perception.seams): registries, names, keypoints by name."""

from __future__ import annotations

import numpy as np
import pytest

from glamr_core.errors import ConfigError, InputDataError
from glamr_core.perception import seams
from glamr_core.perception.landmarks import PoseLandmarks, PoseRoi, blazepose_keypoints
from glamr_core.perception.stage1 import Stage1Config
from glamr_core.types import KeypointFormat


def test_unknown_names_are_config_errors_listing_the_registered_ones() -> None:
    with pytest.raises(ConfigError, match=r"detector must be one of the registered \['hog'\]"):
        Stage1Config(detector="yolo")
    with pytest.raises(ConfigError, match=r"keypoint_model .*\['blazepose'\], got 'vitpose'"):
        Stage1Config(keypoint_model="vitpose")
    assert Stage1Config().detector == "hog" and Stage1Config().keypoint_model == "blazepose"


def test_registry_entries_resolve_by_module_path(monkeypatch: pytest.MonkeyPatch) -> None:
    from glamr_core.perception.detector import HogPeopleDetector

    det = seams.build_detector("hog", Stage1Config())
    assert isinstance(det, HogPeopleDetector) and det.person_fraction == 0.8
    monkeypatch.setitem(seams.DETECTORS, "broken", "glamr_core.perception.nowhere:Thing")
    with pytest.raises(ConfigError, match="cannot load"):
        seams.build_detector("broken", Stage1Config(detector="broken"))
    with pytest.raises(ConfigError, match="registered"):
        seams.build_keypoint_model("nothing", Stage1Config())


def _landmarks(rng: np.random.Generator) -> PoseLandmarks:
    return PoseLandmarks(
        image_xyz=rng.uniform(0, 500, (39, 3)),
        visibility=rng.uniform(0, 1, 39),
        presence=rng.uniform(0, 1, 39),
        world=rng.normal(0, 0.5, (39, 3)),
        pose_score=0.8,
        roi=PoseRoi(0, 0, 100, 0),
    )


def test_message_keypoints_by_name_equal_the_blazepose_index_mapping() -> None:
    """COCO-17 by name from the BlazePose adapter = BlazePose's rows (0, 2, 5, 7, 8, 11-16,
    23-28), confidence min(visibility, presence) x pose score; OpenPose-18's neck between the
    shoulders."""
    lm = _landmarks(np.random.default_rng(0))
    kp = blazepose_keypoints(lm)
    idx = [0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28]
    coco = seams.keypoints_in_format(kp, KeypointFormat.COCO17)
    np.testing.assert_array_equal(coco[:, :2], lm.image_xyz[idx, :2])
    np.testing.assert_array_equal(
        coco[:, 2], np.minimum(lm.visibility[idx], lm.presence[idx]) * lm.pose_score
    )
    op = seams.keypoints_in_format(kp, KeypointFormat.OPENPOSE18)
    assert op.shape == (18, 3)
    np.testing.assert_array_equal(op[1, :2], (coco[5, :2] + coco[6, :2]) / 2)
    assert op[1, 2] == min(coco[5, 2], coco[6, 2]) and (op[2] == coco[6]).all()
    np.testing.assert_array_equal(kp.box(), lm.body_box())
    with pytest.raises(ConfigError):
        seams.keypoints_in_format(kp, KeypointFormat.SMPL24)
    with pytest.raises(InputDataError, match="left_tail"):
        kp.index(["left_hip", "left_tail"])
