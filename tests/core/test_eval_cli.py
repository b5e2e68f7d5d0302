"""`glamr eval` and `glamr make-synth --bvh` end to end on tiny generated sequences."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from glamr_core.baselines import camera_frame_baseline
from glamr_core.synth.bags import read_sequence_bag, write_result_bag, write_sequence_bag
from glamr_core.synth.bodyfns import joints_fn
from glamr_core.synth.camera import CameraPathConfig
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from glamr_ros.tools import cli
from tests.core.synth.helpers import pool
from tests.core.test_corpus import cmu_bvh_text


@pytest.fixture(scope="module")
def gt_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    spec = SequenceSpec("tiny", seed=5, duration_s=6.0, num_people=2,
                        camera=CameraPathConfig("pan", pan_period_s=3.0))  # fmt: skip
    seq = generate_sequence(spec, pool(), joints_fn(), "test")
    return write_sequence_bag(seq, tmp_path_factory.mktemp("gt") / "tiny")


def test_eval_ground_truth_scores_zero(gt_bag: Path, tmp_path: Path) -> None:
    seq = read_sequence_bag(gt_bag)
    res = write_result_bag(seq.ground_truth, tmp_path / "perfect")
    assert cli.main(["eval", str(res), "--gt", str(gt_bag), "--out", str(tmp_path / "r")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    total = report["sequences"]["tiny"]["total"]
    for key in ("g_mpjpe", "g_pve", "w_mpjpe", "wa_mpjpe", "pa_mpjpe_vis", "accel", "cam_rot"):
        assert total[key] == pytest.approx(0.0, abs=0.05), key
    assert total["coverage"] == pytest.approx(100.0)
    assert "G-MPJPE" in (tmp_path / "r.md").read_text()


def test_eval_baseline_and_best_of_k(
    gt_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    seq = read_sequence_bag(gt_bag)
    T0 = seq.ground_truth[0].T_world_cam
    lin = write_result_bag(camera_frame_baseline(seq.observations, T0, joints_fn(), "linear"),
                           tmp_path / "lin")  # fmt: skip
    last = write_result_bag(camera_frame_baseline(seq.observations, T0, joints_fn(), "last"),
                            tmp_path / "last")  # fmt: skip
    assert cli.main(["eval", str(lin), "--gt", str(gt_bag), "--out", str(tmp_path / "a.json")]) == 0
    out = capsys.readouterr().out
    assert "G-MPJPE" in out and "p0" in out
    a = json.loads((tmp_path / "a.json").read_text())["sequences"]["tiny"]
    # A panning camera taken as static: the camera error is real and the global error large.
    assert a["total"]["cam_rot"] > 1.0
    assert a["total"]["g_mpjpe"] > a["total"]["pa_mpjpe_vis"] > 10.0
    assert cli.main(["eval", str(lin), str(last), "--gt", str(gt_bag), "--out",
                     str(tmp_path / "k")]) == 0  # fmt: skip
    k = json.loads((tmp_path / "k.json").read_text())["sequences"]["tiny"]
    for pid, person in k["people"].items():
        inv = person["pa_mpjpe_inv"]
        if inv is not None:  # best of the two samples is no worse than the first alone
            assert inv <= a["people"][pid]["pa_mpjpe_inv"] + 1e-9


def test_eval_missing_topic_is_a_clear_error(
    gt_bag: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The GT bag has no /humans/global_poses: exit 1 with a message naming the bag's topics.
    assert cli.main(["eval", str(gt_bag), "--gt", str(gt_bag)]) == 1
    assert "/humans/global_poses" in capsys.readouterr().err


def test_make_synth_from_bvh(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bvh = tmp_path / "walk.bvh"
    bvh.write_text(cmu_bvh_text(num_frames=121))
    spec = tmp_path / "spec.yaml"
    spec.write_text("name: mine\nseed: 3\nduration_s: 5\nnum_people: 1\n"
                    "camera: {kind: orbit, distance: 5.0, jitter_deg: 1.0}\n")  # fmt: skip
    args = ["make-synth", "--bvh", str(bvh), "--skeleton", "cmu", "--spec", str(spec),
            "--out", str(tmp_path / "out")]  # fmt: skip
    assert cli.main(args) == 0
    seq = read_sequence_bag(tmp_path / "out" / "mine")
    assert seq.info["spec"]["camera"]["kind"] == "orbit"
    assert len(seq.ground_truth) == 150
    assert seq.info["people"][0]["clips"][0] == "walk"
    # Same again without --force: refused; with it, identical content.
    assert cli.main(args) == 1
    assert cli.main([*args, "--force"]) == 0
    again = read_sequence_bag(tmp_path / "out" / "mine")
    np.testing.assert_array_equal(seq.ground_truth[40].humans[0].joints,
                                  again.ground_truth[40].humans[0].joints)  # fmt: skip


def test_observation_stats_measure_the_noise(gt_bag: Path) -> None:
    from glamr_core.synth.stats import observation_stats

    s = observation_stats([read_sequence_bag(gt_bag)])
    assert s["detected_person_frames"] > 50
    assert 30.0 < s["pa_mpjpe_mm"] < 80.0
    assert 0.03 < s["depth_err_rel"] < 0.3
    assert s["lateral_err_m"] < 0.05
    assert 0.005 < s["kp_err_frac_median"] < 0.05


def test_result_without_camera_topic_scores_people_only(gt_bag: Path, tmp_path: Path) -> None:
    from glamr_core import msgconv
    from glamr_core.bagio import BagWriter
    from glamr_core.eval_cli import evaluate_bags

    seq = read_sequence_bag(gt_bag)
    with BagWriter(tmp_path / "humans_only") as bag:
        bag.add_topic("/humans/global_poses", msgconv.T_HUMANS)
        for f in seq.ground_truth:
            bag.write_msg("/humans/global_poses", f.stamp_ns, msgconv.humans_to_msg(f))
    score = evaluate_bags([tmp_path / "humans_only"], gt_bag, pve=False)
    assert score.total.values["g_mpjpe"] == pytest.approx(0.0, abs=0.05)
    assert np.isnan(score.total.values["cam_rot"])  # no camera estimate: no camera metric
