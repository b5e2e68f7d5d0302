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
