"""glamr_core.odometry: the drift model, the robot TF written into a bag and read back as
stage IV camera evidence."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from glamr_core.bagio import BagReader, BagWriter
from glamr_core.odometry import (
    OdometryDrift,
    RobotTfWriter,
    base_to_camera,
    drifted_odometry,
    tf_camera_evidence,
)

S = 1_000_000_000


def _line(T: int, speed: float, fps: float = 30.0) -> np.ndarray:
    """A base driving along +x at ``speed`` m/s."""
    out = np.tile(np.eye(4), (T, 1, 1))
    out[:, 0, 3] = speed * np.arange(T) / fps
    return out


def _yaw(R: np.ndarray) -> float:
    return math.degrees(math.atan2(R[1, 0], R[0, 0]))


def test_drift_model_scale_and_yaw() -> None:
    T, fps = 1801, 30.0  # one minute
    stamps = (np.arange(T) * S / fps).astype(np.int64)
    path = _line(T, 10.0 / 60)  # 10 m in a minute
    exact = drifted_odometry(path, stamps, OdometryDrift(0.0, 0.0))
    assert np.allclose(exact, path, atol=1e-12)
    scaled = drifted_odometry(path, stamps, OdometryDrift(0.01, 0.0))
    assert math.isclose(scaled[-1, 0, 3], 10.1, rel_tol=1e-9)
    still = drifted_odometry(np.tile(np.eye(4), (T, 1, 1)), stamps, OdometryDrift(0.01, 3.0))
    assert math.isclose(_yaw(still[-1, :3, :3]), 3.0, rel_tol=1e-9)
    assert np.allclose(still[:, :3, 3], 0.0)
    both = drifted_odometry(path, stamps, OdometryDrift(0.01, 3.0))
    # the heading error turns the path: about 10.1 m * sin(1.5 deg) sideways at the end
    assert 0.2 < both[-1, 1, 3] < 0.3
    assert np.allclose(both[0], path[0])


def test_robot_tf_in_a_bag_gives_the_camera_as_evidence(tmp_path: Path) -> None:
    T = 10
    stamps = [S + k * S // 10 for k in range(T)]
    T_wc = np.tile(base_to_camera(1.2), (T, 1, 1))
    T_wc[:, 0, 3] = np.linspace(0, 1, T)  # moving forward
    with BagWriter(tmp_path / "bag") as bag:
        w = RobotTfWriter(bag, T_wc, stamps, OdometryDrift(0.0, 0.0), "camera_optical")
        for k in range(T):
            w.write(k)
    with BagReader(tmp_path / "bag") as bag:
        assert {"/tf", "/tf_static"} <= set(bag.topics)
        ev = tf_camera_evidence(bag, [*stamps, stamps[-1] + S], "camera_optical")
    assert sorted(ev) == stamps  # the stamp after the last TF is not covered
    for k, s in enumerate(stamps):
        assert np.allclose(ev[s][0].T_fixed_camera, T_wc[k], atol=1e-9)
    with BagReader(tmp_path / "bag") as bag:
        assert tf_camera_evidence(bag, stamps, "other_frame") == {}


def test_make_synth_tf_writes_the_robot_tf_into_suite_bags(tmp_path: Path) -> None:
    import json

    from glamr_core.synth.suite import MotionPool, build_suite, suite_specs, with_overrides
    from tests.core.synth.helpers import pool

    spec = with_overrides(next(s for s in suite_specs() if s.name == "walk_1p"), duration_s=1.0)
    clips = pool()
    mp = MotionPool(clips, [c.name.startswith("walk") for c in clips], "test")
    (bag,) = build_suite(tmp_path / "s", [spec], pool=mp, log=lambda _s: None,
                         tf=OdometryDrift(0.01, 3.0))  # fmt: skip
    index = json.loads((tmp_path / "s" / "suite.json").read_text())
    assert index["robot_tf"] == {"scale_error": 0.01, "yaw_drift_deg_per_min": 3.0}
    with BagReader(bag) as r:
        assert r.topics["/tf"].msgcount == r.topics["/glamr/observations"].msgcount
        stamps = [m.stamp_ns for m in r.messages(["/glamr/observations"])]
        ev = tf_camera_evidence(r, stamps, "camera")
        gt = [r.deserialize(m) for m in r.messages(["/gt/camera_pose"])]
    assert sorted(ev) == stamps
    p = gt[0].pose.position  # frame 0: odom = the true world
    assert np.allclose(ev[stamps[0]][0].T_fixed_camera[:3, 3], [p.x, p.y, p.z], atol=1e-9)
