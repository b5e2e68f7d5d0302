"""``glamr soak`` (glamr_ros/tools/soak.py): a short looped run through the real graph checks the
mechanism: every node's RSS sampled, growth measured over several looped passes, the Ctrl-C
stop timed, no orphan, the outputs finalised. The 30-minute run is docs/results/soak.md."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest

from glamr_core.synth.bags import write_sequence_bag
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from glamr_ros.tools import soak
from tests.core.synth.helpers import joints_fn, pool

NODES = {"glamr run", "bag_player", "infiller", "traj_pred", "optimizer", "recorder"}


@pytest.mark.slow
def test_a_short_soak_samples_every_node_and_times_the_stop(tmp_path: Path) -> None:
    spec = SequenceSpec(name="t", seed=3, duration_s=1.0, num_people=1)
    bag = write_sequence_bag(generate_sequence(spec, pool(), joints_fn, "test"), tmp_path / "seq")
    parser = argparse.ArgumentParser()
    soak.add_arguments(parser)
    args = parser.parse_args([str(bag), "--out", str(tmp_path / "soak"), "--duration", "60",
                              "--warmup", "20", "--sample-period", "2",
                              "--report", str(tmp_path / "report")])  # fmt: skip
    rc = soak.run(args)
    data = json.loads((tmp_path / "report.json").read_text())
    assert rc == (1 if data["goals_missed"] else 0)
    rows = {r["name"]: r for r in data["processes"]}
    assert set(rows) == NODES, sorted(rows)
    for r in rows.values():
        assert r["samples"] >= 15 and r["rss_ref_mb"] > 50, r  # sampled after the warm-up
        assert math.isfinite(r["growth_pct"]) and r["restarts"] == 0
        assert r["t_end_s"] - r["t_ref_s"] > 30
    assert data["passes"] > 2, data["frames_out"]  # a stream of looped passes went through
    assert data["exit_status"] == 130 and data["orphans"] == []
    assert data["nodes_stop_s"] is not None and data["stop_s"] is not None
    assert 0 < data["nodes_stop_s"] <= data["run_stop_s"] <= data["stop_s"]
    assert data["outputs_readable"] and data["summary_written"] and data["interrupted"]
    assert data["outputs_global_poses"] == data["frames_out"]
    csv = (tmp_path / "soak" / "rss.csv").read_text().splitlines()
    assert csv[0] == "t_s,name,pid,rss_kb" and len(csv) > 6 * 15
    assert "Ctrl-C" in (tmp_path / "report.md").read_text()
