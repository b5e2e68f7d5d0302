"""glamr_core.perception.bench: the work-cost fit behind stage1.WorkCosts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from glamr_core.errors import InputDataError
from glamr_core.perception.bench import fit_work_costs, main


def _run(rng: np.random.Generator, frames: int, noise: float) -> dict[str, Any]:
    records: list[dict[str, Any]] = []
    for _ in range(frames):
        lm, det, n = int(rng.integers(1, 9)), int(rng.integers(0, 4)), int(rng.integers(0, 6))
        kpx = float(rng.uniform(200, 700))
        cpu = 6 + 12 * lm + 14 * det + 0.13 * kpx + 3 * n + noise * rng.standard_normal()
        people = [{"visible": True}] * n + [{"visible": False}]
        work = {"landmark": lm, "detector": det, "hog_kpx": kpx}
        records.append({"cpu_ms": cpu, "work": work, "people": people})
    return {"records": records}


def test_fit_recovers_known_unit_costs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rng = np.random.default_rng(0)
    fit = fit_work_costs([_run(rng, 300, 0.0), _run(rng, 100, 0.0)])
    expect = {"frame_ms": 6, "landmark_ms": 12, "detector_ms": 14, "hog_ms_per_kpx": 0.13}
    for k, v in expect.items():
        assert fit[k] == pytest.approx(v, abs=1e-6), k
    assert fit["person_ms"] == pytest.approx(3.0) and fit["frames"] == 400
    noisy = fit_work_costs([_run(rng, 400, 2.0)])
    assert noisy["landmark_ms"] == pytest.approx(12, abs=0.5)
    assert 0.5 < noisy["median_abs_residual_ms"] < 3.0
    f = tmp_path / "run.json"
    f.write_text(json.dumps(_run(rng, 50, 0.0)))
    assert main(["--fit-costs", str(f)]) == 0
    assert "landmark_ms" in capsys.readouterr().out


def test_fit_refuses_runs_without_work_counts() -> None:
    old = {"records": [{"cpu_ms": 10.0, "people": []} for _ in range(20)]}
    with pytest.raises(InputDataError, match="work counts"):
        fit_work_costs([old])


def _gt_run(gt: dict[str, Any], drop: int, seed: int | None) -> dict[str, Any]:
    """A saved run that reports every GT box of every GT frame (one track per identity), less
    the first ``drop`` tall boxes."""
    n_frames = max(int(f) for f in gt["frames"]) + 1
    records: list[dict[str, Any]] = [
        {"frame": i, "cpu_ms": 20.0, "ms": 20.0, "people": []} for i in range(n_frames)
    ]
    dropped = 0
    for f, boxes in gt["frames"].items():
        for b in boxes:
            tall = b["box"][3] - b["box"][1] >= 80 and not b.get("occluded")
            if tall and dropped < drop:
                dropped += 1
                continue
            records[int(f)]["people"].append(
                {"id": b["id"], "visible": True, "box": b["box"], "reprojection_px": 1.0}
            )
    for r in records:  # frames without GT: one person, so that the cost is defined everywhere
        r["people"] = r["people"] or [{"id": "x", "visible": True, "box": [0, 0, 1, 1],
                                       "reprojection_px": 1.0}]  # fmt: skip
    return {"video": "vtest.avi", "fps": 10.0, "frames": n_frames, "load_average": [1.0],
            "dither_seed": seed, "records": records}  # fmt: skip


def test_spread_scores_each_run_and_their_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from glamr_core.paths import repo_root
    from glamr_core.perception.bench import spread

    gt = json.loads((repo_root() / "tests" / "data" / "vtest_gt.json").read_text())
    sp = spread([("a", _gt_run(gt, 0, None)), ("b", _gt_run(gt, 3, 1))], gt)
    a, b = sp["runs"]
    assert a["recall_tall"] == 1.0 and a["precision"] == 1.0 and a["id_switches"] == 0
    assert b["tall_found"] == b["tall_boxes"] - 3 and b["dither_seed"] == 1
    assert sp["spread"]["recall_tall"]["min"] == b["recall_tall"]
    assert sp["spread"]["recall_tall"]["max"] == 1.0
    files = []
    for name, drop in (("r0", 0), ("r1", 3)):
        f = tmp_path / f"{name}.json"
        f.write_text(json.dumps(_gt_run(gt, drop, None)))
        files.append(str(f))
    out = tmp_path / "spread"
    assert main(["--spread", *files, "--out", str(out)]) == 0
    assert "| r1 | none |" in capsys.readouterr().out
    assert json.loads(out.with_suffix(".json").read_text())["spread"]["recall_tall"]["min"] < 1
    other = dict(_gt_run(gt, 0, None), video="other.avi")
    with pytest.raises(InputDataError, match="one video"):
        spread([("a", _gt_run(gt, 0, None)), ("o", other)], gt)


def test_runs_record_the_package_versions_that_move_the_figures() -> None:
    from glamr_core.paths import repo_root
    from glamr_core.perception.bench import spread, spread_table, summarise
    from glamr_core.perception.video import software_versions

    v = software_versions()
    assert v["numpy"] == np.__version__ and v["opencv-python-headless"] != "not installed"
    gt = json.loads((repo_root() / "tests" / "data" / "vtest_gt.json").read_text())
    old, new = _gt_run(gt, 0, None), dict(_gt_run(gt, 0, 1), versions=v)
    assert summarise(new, gt)["run"]["versions"] == v
    assert summarise(old, gt)["run"]["versions"] == {}  # records made before they were kept
    text = spread_table(spread([("old", old), ("new", new)], gt))
    assert "Software: not recorded in the run" in text
    assert f"numpy {np.__version__}" in text


def test_model_speed_times_each_model_file_on_this_cpu() -> None:
    from glamr_core.perception.bench import model_speed, model_speed_table

    ms = model_speed(runs=3)
    assert [r["model"] for r in ms["models"]] == [
        "landmarks (float)", "landmarks (int8mid)", "detector (float)", "detector (int8mid)"
    ]  # fmt: skip
    for r in ms["models"]:
        assert r["runs"] == 3 and 0.1 < r["cpu_ms_median"] <= r["cpu_ms_p90"] < 10_000
    assert set(ms["isa"]) <= {"avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8"}
    text = model_speed_table(ms)
    assert "pose_landmark_full_noseg_int8mid.tflite" in text and "CPU: " in text
    assert "pose_detection_int8mid.tflite" in text


def test_held_people_count_as_tracked_and_their_boxes_score_only_when_asked() -> None:
    """A run whose first 3 tall GT boxes are reported held (the landmark schedule: visible
    False, the filter's box): the visible-only recall misses them, the held-counted one does
    not; the cost is divided by the people tracked (visible + held), and per visible person
    beside it."""
    from glamr_core.paths import repo_root
    from glamr_core.perception.bench import spread, summarise
    from glamr_core.perception.gt_tool import score

    gt = json.loads((repo_root() / "tests" / "data" / "vtest_gt.json").read_text())
    run = _gt_run(gt, 0, None)
    held = 0
    for f in sorted(gt["frames"], key=int):
        for p in run["records"][int(f)]["people"]:
            b = p["box"]
            if held < 3 and b[3] - b[1] >= 80:
                p.update(visible=False, held=True, reprojection_px=None)
                held += 1
    tall = score(run, gt, 80.0)["tall_boxes"]
    assert score(run, gt, 80.0)["recall_tall"] == pytest.approx((tall - 3) / tall)
    assert score(run, gt, 80.0, count_held=True)["recall_tall"] == 1.0
    s = summarise(run, gt)
    c = s["cost_ms_per_person_frame"]
    assert c["person_frames"] - c["visible_person_frames"] == 3
    assert s["detection_with_held"]["recall_tall"] == 1.0
    assert c["cpu_p95_per_visible"] >= c["cpu_p95"]
    row = spread([("h", run)], gt)["runs"][0]
    assert row["tall_found_with_held"] == row["tall_found"] + 3 and row["held_share"] > 0
