"""The committed demo bag (bags/demo): its content, its exact rebuild, and the demo graph."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import cv2
import numpy as np
import pytest

from glamr_core import bagio, imageconv
from glamr_core.geometry import quaternion_to_matrix, rotation_angle
from glamr_core.paths import data_dir
from glamr_core.virtual_camera import AxisPath, CameraPath
from glamr_ros.tools.make_bag import (
    COMPRESSED_TOPIC,
    GT_FRAME_ID,
    GT_INFO_TOPIC,
    GT_POSE_TOPIC,
    INFO_TOPIC,
)
from tests.ros.conftest import ROOT, GraphFactory

DEMO = ROOT / "bags" / "demo"


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "make_demo_bag", ROOT / "bags" / "make_demo_bag.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _frames(path: Path, topic: str) -> list[tuple[int, bytes]]:
    with bagio.BagReader(path) as bag:
        out = []
        for m in bag.messages([topic]):
            msg = bag.deserialize(m)
            out.append((msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec, bytes(msg.data)))
        return out


def test_demo_bag_holds_200_jpeg_frames_camera_info_and_the_exact_pan() -> None:
    script = _script()
    size = sum(f.stat().st_size for f in DEMO.iterdir())
    assert size < 6_000_000, "the committed demo bag should stay a few MB"
    with bagio.BagReader(DEMO) as bag:
        counts = {t: i.msgcount for t, i in bag.topics.items()}
        assert counts == {
            COMPRESSED_TOPIC: 200,
            INFO_TOPIC: 200,
            GT_POSE_TOPIC: 200,
            GT_INFO_TOPIC: 1,
        }
        (info_msg,) = [bag.deserialize(m) for m in bag.messages([GT_INFO_TOPIC])]
        info = json.loads(info_msg.data)
        first = bag.deserialize(next(iter(bag.messages([COMPRESSED_TOPIC]))))
        cams = [bag.deserialize(m) for m in bag.messages([INFO_TOPIC])]
        poses = [bag.deserialize(m) for m in bag.messages([GT_POSE_TOPIC])]
    assert "jpeg" in first.format
    assert info["source_video"] == "vtest.avi" and info["output_size"] == [384, 288]
    assert imageconv.compressed_to_array(first, "rgb8").shape == (288, 384, 3)
    Kv = np.array(info["K_output"])
    assert info["fps"] == 10.0 and info["virtual_camera"] and info["zoom"] > 1.0
    for cam in cams:
        np.testing.assert_allclose(np.asarray(cam.k).reshape(3, 3), Kv)
    path = CameraPath(**{a: AxisPath(**v) for a, v in info["path"].items()})
    assert path == script.DEMO_PATH
    angles = []
    for k, pose in enumerate(poses):
        assert pose.header.frame_id == GT_FRAME_ID
        o = pose.pose.orientation
        R = quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w]))
        np.testing.assert_allclose(R, path.relative_rotation(k / 10.0), atol=1e-9)
        angles.append(float(np.rad2deg(rotation_angle(R))))
    assert max(angles) == pytest.approx(4.0, abs=0.01)  # "a virtual pan of a few degrees"


def test_demo_bag_script_rebuilds_it_exactly(tmp_path: Path) -> None:
    """Byte for byte with the OpenCV version that made it (decoding and JPEG are OpenCV's);
    with another version: the same stamps and ground truth, pixels within JPEG noise."""
    if not (data_dir() / "videos" / "vtest.avi").is_file():
        pytest.skip(f"vtest.avi not in {data_dir()} (set GLAMR_DATA_DIR)")
    rebuilt = tmp_path / "demo"
    assert _script().main(["--out", str(rebuilt)]) == 0
    with bagio.BagReader(DEMO) as bag:
        made_with = json.loads(bag.deserialize(next(iter(bag.messages([GT_INFO_TOPIC])))).data)
    if made_with["opencv_version"] == cv2.__version__:
        assert (rebuilt / "bag.mcap").read_bytes() == (DEMO / "bag.mcap").read_bytes()
        return
    for topic in (GT_POSE_TOPIC, INFO_TOPIC):  # no OpenCV in these: identical CDR
        with bagio.BagReader(rebuilt) as new, bagio.BagReader(DEMO) as old:
            assert [(m.stamp_ns, bytes(m.data)) for m in new.messages([topic])] == [
                (m.stamp_ns, bytes(m.data)) for m in old.messages([topic])
            ]
    with bagio.BagReader(rebuilt) as new, bagio.BagReader(DEMO) as old:
        pairs = zip(new.messages([COMPRESSED_TOPIC]), old.messages([COMPRESSED_TOPIC]), strict=True)
        for a, b in pairs:
            pa = imageconv.compressed_to_array(new.deserialize(a), "rgb8").astype(float)
            pb = imageconv.compressed_to_array(old.deserialize(b), "rgb8").astype(float)
            assert np.abs(pa - pb).mean() < 3.0


@pytest.mark.ros
@pytest.mark.slow  # the demo script test below runs the same graph through scripts/demo.sh
def test_demo_graph_plays_every_frame_into_the_recorder(
    ros_graph: GraphFactory, tmp_path: Path
) -> None:
    """The demo command's graph (glamr_ros/launch/demo.yaml), real processes, lockstep."""
    out = tmp_path / "recorded"
    graph = ros_graph(
        ROOT / "glamr_ros" / "launch" / "demo.yaml", {"bag": str(DEMO), "out": str(out)}
    )
    assert graph.wait(timeout=120) == 0
    assert _frames(out, COMPRESSED_TOPIC) == _frames(DEMO, COMPRESSED_TOPIC)
    assert any("200 frames out" in line for line in graph.lines("recorder"))


@pytest.mark.ros
def test_demo_script_reports_n_frames_in_n_frames_out(tmp_path: Path) -> None:
    """scripts/demo.sh (the README's demo command), set-up skipped: the venv is this one."""
    env = {
        **os.environ,
        "DEMO_SKIP_SETUP": "1",
        "DEMO_GRAPH": "0",
        "DEMO_OUT": str(tmp_path / "demo"),
    }
    env["GLAMR_VENV"] = str(Path(sys.executable).parent.parent)
    run = subprocess.run(
        ["bash", str(ROOT / "scripts" / "demo.sh")],
        env=env, capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert run.returncode == 0, run.stdout + run.stderr
    assert "200 frames in, 200 frames out" in run.stdout
    assert "every frame in order, same stamp and bytes" in run.stdout
    assert "all topics: 601 messages in, 601 out (every topic complete)" in run.stdout
    assert (tmp_path / "demo" / "latest" / "recorded" / "metadata.yaml").is_file()
