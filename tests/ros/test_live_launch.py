"""glamr_ros/launch/live.yaml: the robot's launch (caller's domain, live mode, remappable inputs,
the fixed frame), and the acceptance test as a robot would use it: a separate process publishes
the demo bag's images, camera_info and TF in real time (glamr robot-sim), another listens as a
planner (glamr robot-planner)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from glamr_ros.graph.launcher import load_launch_file, parse_launch
from glamr_ros.graph.rosenv import RosEnv, lease_domain

ROOT = Path(__file__).resolve().parents[2]
LIVE = ROOT / "glamr_ros" / "launch" / "live.yaml"


def test_live_launch_is_for_a_robot() -> None:
    spec = load_launch_file(LIVE, {"image": "/head/image_raw", "fixed_frame": "map"})
    assert spec.domain == "inherit"  # the caller's ROS_DOMAIN_ID, not a private one
    assert [n.name for n in spec.nodes] == ["tracker_hmr", "infiller", "traj_pred", "optimizer"]
    assert all(n.parameters["mode"] == "live" for n in spec.nodes)  # sensor-data QoS inputs
    remaps = dict(spec.nodes[0].remappings)
    assert remaps["/camera/image_raw"] == "/head/image_raw"
    assert remaps["/camera/image_raw/compressed"] == "/camera/image_raw/compressed"
    assert remaps["/camera/camera_info"] == "/camera/camera_info"
    opt = spec.nodes[-1].parameters
    assert opt["fixed_frame"] == "map" and opt["use_tf"] is True
    assert load_launch_file(LIVE, {"domain": "auto"}).domain == "auto"


def test_a_launch_file_may_name_its_domain() -> None:
    nodes = [{"name": "a", "node": "talker"}]
    assert parse_launch({"nodes": nodes}).domain == "auto"
    assert parse_launch({"nodes": nodes, "domain": 7}).domain == "7"


@pytest.mark.slow
def test_live_graph_on_the_demo_bag_as_a_robot(tmp_path: Path) -> None:
    """The demo bag (three times) at 10 Hz in real time with TF from its virtual camera: the
    planner gets poses in odom, body TF under odom (live mode has no end of stream: the last
    frames in the fixed lag are never committed, so one 20 s pass on a slow machine may commit
    nothing)."""
    bag = ROOT / "bags" / "demo"
    if not (bag / "metadata.yaml").is_file():
        pytest.skip("no demo bag")
    with lease_domain() as lease:
        env = RosEnv(lease.domain_id).child_env()
        glamr = [sys.executable, "-m", "glamr_ros.tools.cli"]
        launch = subprocess.Popen([*glamr, "launch", str(LIVE), "--quiet", "--log-dir",
                                   str(tmp_path / "logs")], env=env, cwd=ROOT,
                                  start_new_session=True)  # fmt: skip
        try:
            planner = subprocess.Popen([*glamr, "robot-planner", "--duration", "500", "--idle",
                                        "30", "--out", str(tmp_path / "planner.json")],
                                       env=env, cwd=ROOT, stdout=subprocess.DEVNULL)  # fmt: skip
            subprocess.run([*glamr, "robot-sim", str(bag), "--fps", "10", "--loop", "3",
                            "--tf-from-gt",
                            "--wait-for", "/tracker_hmr", "--out", str(tmp_path / "robot.json")],
                           env=env, cwd=ROOT, check=True, timeout=700,
                           stdout=subprocess.DEVNULL)  # fmt: skip
            planner.wait(timeout=600)
        finally:
            os.killpg(launch.pid, signal.SIGINT)
            launch.wait(timeout=60)
    robot = json.loads((tmp_path / "robot.json").read_text())
    got = json.loads((tmp_path / "planner.json").read_text())
    assert robot["frames_published"] == 600
    assert got["received"] > 0, got
    assert got["frame_ids"] == ["odom"]
    assert got["body_tf_parents"] in ([], ["odom"])
