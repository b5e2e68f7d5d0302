"""glamr_core.bench.heldout: the cells it runs and the ratios it reports (on a made-up
bench-pipeline report; the real runs are the benchmark)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from glamr_core.bench import heldout as H


def _report(command: str) -> dict:
    def row(method: str, overall: float, per: dict[str, float]) -> dict:
        return {"method": method, "g_mpjpe": overall,
                "per_sequence": {k: {"g_mpjpe": v} for k, v in per.items()}}  # fmt: skip

    return {"header": {"command": command}, "weights": {}, "load_average_at_start": [1.0],
            "accuracy": {"sequences": ["a", "b"], "rows": [
                row("camera-frame + linear", 2000.0, {"a": 1000.0, "b": 3000.0}),
                row("batch (learned III)", 1000.0, {"a": 800.0, "b": 1200.0}),
                row("causal L=10 W=45 S=5 (learned III)", 1100.0, {"a": 800.0, "b": 1500.0}),
            ]}}  # fmt: skip


def test_summary_ratios_per_sequence_and_overall() -> None:
    s = {r["sequence"]: r for r in H.summarise(_report("x"))}
    assert list(s) == ["a", "b", "overall"]
    assert s["a"]["batch_over_baseline"] == pytest.approx(0.8)
    assert s["b"]["causal_over_batch"] == pytest.approx(1.25)
    assert s["overall"]["batch_over_baseline"] == pytest.approx(0.5)
    assert s["overall"]["causal_over_batch"] == pytest.approx(1.1)
    t = H.table([{"weights": "w", "suite": "s", "summary": list(s.values())}])
    assert "| w | s | **overall** |  | 2000 | 1000 | 1100 | 0.50x | 1.10x |" in t


def test_cells_name_the_weights_and_reuse_a_matching_report(tmp_path: Path) -> None:
    a = H.cell_args(tmp_path, H.HELDOUT_SUITE, 600, ["pan_1p"], tmp_path / "c")
    assert a[a.index("--weights-dir") + 1] == str(tmp_path)
    assert a[a.index("--suite") + 1] == H.HELDOUT_SUITE and a[a.index("--only") + 1] == "pan_1p"
    assert "--weights-dir" not in H.cell_args(None, "glamr-synth-v2", 600, [], tmp_path / "c")
    out = tmp_path / "c"
    out.with_suffix(".json").write_text(
        json.dumps(_report("glamr bench-pipeline " + " ".join(a))))  # fmt: skip
    assert H.run_cell(a, out, rerun=False)["accuracy"]["sequences"] == ["a", "b"]
