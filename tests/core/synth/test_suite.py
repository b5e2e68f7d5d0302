"""The fixed suite: its definition, and (slow, needs the corpus) byte-identical regeneration."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import pytest

from glamr_core.errors import ConfigError
from glamr_core.synth.suite import (
    SUITE_VERSION,
    SUITE_VERSIONS,
    build_suite,
    corpus_pool,
    default_suite_dir,
    suite_specs,
)


def test_suite_definition() -> None:
    specs = suite_specs()
    assert len(specs) >= 12
    assert len({s.name for s in specs}) == len(specs)
    assert all(20 <= s.duration_s <= 60 and 1 <= s.num_people <= 4 for s in specs)
    assert {s.camera.kind for s in specs} == {"static", "pan", "handheld_walk", "orbit"}
    assert any(s.camera.jitter_deg > 0 for s in specs)
    assert [s.seed for s in specs] == [s.seed for s in suite_specs()]
    assert SUITE_VERSION.startswith("glamr-synth-v")


def test_suite_v2_is_v1_with_clip_choice_steering() -> None:
    v1, v2 = (suite_specs(version=v) for v in SUITE_VERSIONS[:2])
    assert [s.name for s in v1] == [s.name for s in v2]
    for a, b in zip(v1, v2, strict=True):
        assert a.scene.steering == "rotate" and b.scene.steering == "choose"
        assert replace(b, scene=replace(b.scene, steering="rotate")) == a
    assert default_suite_dir(SUITE_VERSIONS[1]).name == SUITE_VERSIONS[1]
    with pytest.raises(ConfigError, match="glamr-synth-v2"):
        suite_specs(version="glamr-synth-v9")



def test_make_synth_duration_lengthens_only_the_chosen_suite_sequences() -> None:
    """``glamr make-synth --only walk_2p --duration 60``: the same sequence (seed, camera,
    people, noise) made 60 s long, under its own name; refused without --only."""
    from glamr_core.synth.cli import suite_selection

    (spec,) = suite_selection(SUITE_VERSIONS[1], ["walk_2p"], 60)
    base = next(s for s in suite_specs(version=SUITE_VERSIONS[1]) if s.name == "walk_2p")
    assert spec.name == "walk_2p_60s" and spec.duration_s == 60.0 != base.duration_s
    assert replace(spec, name=base.name, duration_s=base.duration_s) == base
    assert [s.name for s in suite_selection(SUITE_VERSIONS[1], ["walk_2p"], None)] == ["walk_2p"]
    with pytest.raises(ConfigError, match="needs --only"):
        suite_selection(SUITE_VERSIONS[1], None, 60)

@pytest.mark.slow
def test_suite_sequence_regenerates_byte_identical(tmp_path: Path) -> None:
    try:
        pool = corpus_pool(build=False)
    except Exception as err:  # the corpus is built by `glamr make-corpus`
        pytest.skip(f"motion corpus not built: {err}")
    spec = next(s for s in suite_specs() if s.name == "orbit_shaky_1p")
    digests = []
    for d in ("a", "b"):
        (bag,) = build_suite(tmp_path / d, [spec], pool=pool, log=lambda _s: None)
        digests.append(hashlib.sha256((bag / f"{bag.name}.mcap").read_bytes()).hexdigest())
    assert digests[0] == digests[1]


@pytest.mark.slow
def test_eval_suite_one_sequence(tmp_path: Path) -> None:
    import json

    from glamr_ros.tools import cli

    try:
        corpus_pool(build=False)
    except Exception as err:
        pytest.skip(f"motion corpus not built: {err}")
    base = [
        "eval-suite",
        "--only",
        "orbit_shaky_1p",
        "--suite-dir",
        str(tmp_path / "s"),
        "--no-pve",
    ]
    assert cli.main([*base, "--method", "baseline", "--out", str(tmp_path / "a")]) == 0
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["suite_version"] == SUITE_VERSION and "orbit_shaky_1p" in a["sequences"]
    assert a["suite"]["g_mpjpe"] > 0 and a["suite"]["ms_per_frame"] > 0
    # The same result bags scored as existing bags, and as two samples.
    res = tmp_path / "s" / "results" / "baseline"
    assert cli.main([*base, "--method", "bags", "--results-dir", str(res), str(res),
                     "--out", str(tmp_path / "b")]) == 0  # fmt: skip
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["suite"]["g_mpjpe"] == pytest.approx(a["suite"]["g_mpjpe"])
    assert (
        cli.main([*base, "--method", "py:glamr_core.eval_suite:baseline_last", "--no-write"]) == 0
    )


@pytest.mark.slow
def test_eval_suite_scores_a_sequence_bag_outside_the_suite(tmp_path: Path) -> None:
    """--sequence: a sequence bag under any name and folder (as make-synth --bvh writes) is
    scored with no suite built; its results go next to it; a missing bag is refused."""
    import json
    import shutil

    from glamr_ros.tools import cli

    try:
        pool = corpus_pool(build=False)
    except Exception as err:
        pytest.skip(f"motion corpus not built: {err}")
    spec = next(s for s in suite_specs() if s.name == "orbit_shaky_1p")
    (bag,) = build_suite(tmp_path / "s", [spec], pool=pool, log=lambda _s: None)
    mine = tmp_path / "elsewhere" / "my_clip"
    shutil.copytree(bag, mine)
    args = ["eval-suite", "--sequence", str(mine), "--no-pve", "--method", "baseline",
            "--suite-dir", str(tmp_path / "nosuite"), "--out", str(tmp_path / "r")]  # fmt: skip
    assert cli.main(args) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert list(r["sequences"]) == ["my_clip"] and r["suite"]["g_mpjpe"] > 0
    assert (tmp_path / "elsewhere" / "results" / "baseline" / "my_clip").is_dir()
    assert not (tmp_path / "nosuite").exists()  # nothing built
    assert cli.main(["eval-suite", "--sequence", str(tmp_path / "nope"), "--no-write"]) == 1
