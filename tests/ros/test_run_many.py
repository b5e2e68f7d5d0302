"""glamr run-many: many bags through the graph on Ray, a failing bag reported, reruns resumable.

The default case runs a local Ray with 2 CPUs over a tiny observation bag (stages II-IV, 1 s,
one person) and a corrupt copy of it, in parallel; the slow case simulates a two-node cluster
(a head without CPUs and two nodes of one CPU each, on loopback) and compares with direct
``glamr run`` runs of the same bags.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from glamr_core import bagio
from glamr_core.errors import BagError
from glamr_core.stages import StreamingChain
from glamr_core.synth.bags import read_result_bag, read_sequence_bag, write_sequence_bag
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from glamr_core.types import FrameWorldPoses
from glamr_ros.tools import run_many, run_offline
from glamr_ros.tools.cli import main
from tests.core.synth.helpers import joints_fn, pool

#: summary.json entries that differ between two runs of the same bag (time, paths).
UNSTABLE = {"timings", "throughput_fps", "real_time_factor", "bag", "video"}


def _obs_bag(path: Path, seconds: float, people: int, seed: int = 3) -> Path:
    spec = SequenceSpec(name=path.name, seed=seed, duration_s=seconds, num_people=people)
    write_sequence_bag(generate_sequence(spec, pool(), joints_fn, "test"), path)
    return path


def _corrupt_copy(bag: Path, dest: Path) -> Path:
    """A copy of ``bag`` with 200 bytes of its first chunk flipped (its CRC then fails)."""
    shutil.copytree(bag, dest)
    mcap = next(dest.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 200):
        data[i] ^= 0xFF
    mcap.write_bytes(bytes(data))
    return dest


def _figures(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in UNSTABLE}


def _assert_same_poses(a: list[FrameWorldPoses], b: list[FrameWorldPoses]) -> None:
    assert [f.stamp_ns for f in a] == [f.stamp_ns for f in b]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.T_world_cam, y.T_world_cam)
        assert [h.track_id for h in x.humans] == [h.track_id for h in y.humans]
        for h, g in zip(x.humans, y.humans, strict=True):
            assert h.observed == g.observed
            for k in ("joints", "body_pose", "root_orient", "root_position", "betas"):
                np.testing.assert_array_equal(getattr(h, k), getattr(g, k))


def _fleet(out: Path) -> dict[str, dict[str, Any]]:
    data = json.loads((out / "fleet_summary.json").read_text())
    return {b["name"]: b for b in data["bags"]}


# -- without Ray -------------------------------------------------------------------------------


def test_bags_from_paths_and_globs_with_clear_errors(tmp_path: Path) -> None:
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metadata.yaml").write_text("x")
    (tmp_path / "c.mcap").write_bytes(b"x")
    (tmp_path / "notes.txt").write_text("x")
    bags = run_many.expand_bags([str(tmp_path / "b"), str(tmp_path / "*")])
    assert [p.name for p in bags] == ["b", "a", "c.mcap"]  # given order, once, no notes.txt
    with pytest.raises(BagError, match="does not exist"):
        run_many.expand_bags([str(tmp_path / "nope")])
    with pytest.raises(BagError, match="matches no file"):
        run_many.expand_bags([str(tmp_path / "zz*")])


def test_names_are_unique_and_kept_across_runs(tmp_path: Path) -> None:
    bags = [tmp_path / "x" / "seq", tmp_path / "y" / "seq", tmp_path / "z" / "seq.mcap"]
    out = tmp_path / "out"
    names = run_many.assign_names(bags, out)
    assert [names[b] for b in bags] == ["seq", "seq-2", "seq-3"]
    again = run_many.assign_names([bags[2], tmp_path / "w" / "seq"], out)
    assert again == {bags[2]: "seq-3", tmp_path / "w" / "seq": "seq-4"}


def test_a_done_bag_whose_input_changed_is_not_done(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "b.mcap").write_bytes(b"1234")
    (tmp_path / "out" / "bag").mkdir(parents=True)
    rec = {"bag": str(bag), "fingerprint": run_many.bag_fingerprint(bag)}
    (tmp_path / "out" / "bag" / run_many.MARKER).write_text(json.dumps(rec))
    assert run_many.done_record(tmp_path / "out", "bag", bag) is not None
    (bag / "b.mcap").write_bytes(b"12345")
    assert run_many.done_record(tmp_path / "out", "bag", bag) is None
    assert run_many.done_record(tmp_path / "out", "other", bag) is None


def test_help_explains_outputs_resume_and_clusters(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run-many", "--help"])
    text = capsys.readouterr().out
    for words in ("--address", "--parallel", "fleet_summary.md", "skipped", "ray start --head"):
        assert words in text


# -- a local Ray ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def local_fleet(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("fleet")
    good = _obs_bag(tmp / "good", seconds=1.0, people=1)
    bad = _corrupt_copy(good, tmp / "bad")
    foreign = tmp / "foreign"  # a valid bag without images or observations
    with bagio.BagWriter(foreign) as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        bag.write_msg("/chatter", 1, bagio.typestore().types["std_msgs/msg/String"](data="hi"))
    out = tmp / "out"
    t0 = time.monotonic()
    rc = main(["run-many", str(good), str(bad), str(foreign), "--out", str(out),
               "--parallel", "2", "--no-video", "--quiet"])  # fmt: skip
    return {"rc": rc, "good": good, "bad": bad, "out": out, "wall_s": time.monotonic() - t0}


@pytest.mark.ros
def test_run_many_runs_each_bag_like_glamr_run_and_reports_the_failing_one(
    local_fleet: dict[str, Any],
) -> None:
    out: Path = local_fleet["out"]
    assert local_fleet["rc"] == 1  # one bag failed
    fleet = _fleet(out)
    assert fleet["good"]["status"] == "done" and fleet["bad"]["status"] == "failed"
    assert "Chunk checksum mismatch" in fleet["bad"]["error"]
    assert fleet["foreign"]["status"] == "failed"
    assert "has neither images" in fleet["foreign"]["error"]
    assert (out / "bad.failed" / "error.txt").exists() and not (out / "bad").exists()
    run = out / "good"
    for name in ("summary.json", "top_down.png", "run_many.json", "outputs/metadata.yaml"):
        assert (run / name).exists(), name
    md = (out / "fleet_summary.md").read_text()
    assert "| good | done | 30 | 30 | 1 |" in md and "| bad | failed |" in md
    assert (out / "fleet_summary.png").stat().st_size > 1000
    # the same as glamr run: the graph equals the in-process chain exactly (test_graph), so
    # compare with it, and with glamr run's own summary of those frames
    seq = read_sequence_bag(local_fleet["good"])
    torch.set_num_threads(1)
    ref = StreamingChain(message_precision=True).run(seq.observations)
    _assert_same_poses(read_result_bag(run / "outputs"), ref)
    info = run_offline.BagInfo(local_fleet["good"])
    expected = _figures(json.loads(json.dumps(run_offline.summarise(info, ref, {},
                                                                    "causal graph"))))  # fmt: skip
    got = _figures(json.loads((run / "summary.json").read_text()))
    assert {k: got.get(k) for k in expected} == expected
    # what glamr run adds after summarise: the configuration it ran and the world figures
    assert got["configuration"] == "node defaults" and "camera_centre" in got["world"]
    assert fleet["good"]["frames_out"] == 30 and fleet["good"]["people"] == 1
    # and the run exports like any glamr run folder
    assert main(["export", str(run), "--format", "csv"]) == 0
    assert len((run / "export" / "people.csv").read_text().splitlines()) == 1 + 30


@pytest.mark.ros
def test_a_rerun_skips_the_done_bags(local_fleet: dict[str, Any]) -> None:
    out: Path = local_fleet["out"]
    before = (out / "good" / "summary.json").stat().st_mtime_ns
    t0 = time.monotonic()
    rc = main(["run-many", str(local_fleet["good"]), "--out", str(out), "--quiet"])
    assert rc == 0 and time.monotonic() - t0 < 10.0  # nothing to run: Ray is not even started
    assert _fleet(out)["good"]["status"] == "skipped (done before)"
    assert (out / "good" / "summary.json").stat().st_mtime_ns == before


# -- a simulated two-node cluster ----------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.slow
def test_run_many_on_a_two_node_cluster_equals_direct_glamr_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ray._private.services
    from ray.cluster_utils import Cluster

    # every node of the simulated cluster on loopback (Ray would pick the host's interface)
    monkeypatch.setattr(ray._private.services, "node_ip_address_from_perspective",
                        lambda address=None: "127.0.0.1")  # fmt: skip

    bags = [_obs_bag(tmp_path / "one", 1.0, 1), _obs_bag(tmp_path / "two", 1.5, 2, seed=4)]
    bad = _corrupt_copy(bags[0], tmp_path / "bad")
    direct = {}
    for bag in bags:  # the single runs to compare with
        d = tmp_path / f"direct_{bag.name}"
        assert main(["run", str(bag), "--out", str(d), "--no-video", "--quiet"]) == 0
        direct[bag.name] = d
    mem = 80 * 1024 * 1024
    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 0, "include_dashboard": False, "object_store_memory": mem})  # fmt: skip
    try:
        for _ in range(2):
            cluster.add_node(num_cpus=1, object_store_memory=mem)
        cluster.wait_for_nodes()
        out = tmp_path / "fleet"
        argv = [
            "run-many",
            *map(str, bags),
            str(bad),
            "--out",
            str(out),
            "--no-video",
            "--quiet",
            "--address",
            cluster.address,
            "--node-ip",
            "127.0.0.1",
            "--parallel",
            "2",
        ]
        assert main(argv) == 1
        fleet = _fleet(out)
        assert [fleet[n]["status"] for n in ("one", "two", "bad")] == ["done", "done", "failed"]
        assert fleet["one"]["ray_node"] != fleet["two"]["ray_node"]  # side by side, two nodes
        for bag in bags:
            run = out / bag.name
            assert _figures(json.loads((run / "summary.json").read_text())) == _figures(
                json.loads((direct[bag.name] / "summary.json").read_text())
            )
            _assert_same_poses(read_result_bag(run / "outputs"),
                               read_result_bag(direct[bag.name] / "outputs"))  # fmt: skip
        # rerun: the done bags are skipped, the failed one is tried again (and fails again)
        assert main(argv) == 1
        fleet = _fleet(out)
        assert fleet["one"]["status"] == fleet["two"]["status"] == "skipped (done before)"
        assert fleet["bad"]["status"] == "failed"
    finally:
        cluster.shutdown()
