"""glamr make-bag: frames sampled from a video, virtual camera ground truth, CameraInfo, errors.

Every test writes its own small MJPG video into tmp_path (no committed binaries).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from glamr_core import bagio, imageconv
from glamr_core.geometry import quaternion_to_matrix
from glamr_core.virtual_camera import AxisPath, CameraPath, view_inside, virtual_intrinsics
from glamr_ros.tools import cli
from glamr_ros.tools.make_bag import (
    COMPRESSED_TOPIC,
    DEFAULT_START_STAMP_NS,
    GT_FRAME_ID,
    GT_POSE_TOPIC,
    IMAGE_TOPIC,
    INFO_TOPIC,
    MakeBagConfig,
    make_bag,
    source_intrinsics,
)

W, H = 320, 240


def write_video(path: Path, n: int = 40, fps: float = 20.0) -> Path:
    """MJPG .avi: frame i has a Gaussian blob at the image centre and, top-left, a 40x40 red
    patch whose brightness is 5 * i (so the frame's index can be read back)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (W, H))
    assert writer.isOpened()
    yy, xx = np.mgrid[0:H, 0:W]
    cx, cy = (W - 1) / 2, (H - 1) / 2
    blob = (255 * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 3.0**2))).astype(np.uint8)
    for i in range(n):
        frame = np.repeat(blob[:, :, None], 3, axis=2).copy()
        frame[:40, :40] = (0, 0, 5 * i)  # BGR: red
        writer.write(frame)
    writer.release()
    return path


def _centroid(gray: np.ndarray) -> tuple[float, float]:
    g = gray.astype(np.float64)
    g[g < 40] = 0
    yy, xx = np.mgrid[0 : g.shape[0], 0 : g.shape[1]]
    return float((g * xx).sum() / g.sum()), float((g * yy).sum() / g.sum())


def _read(bag_dir: Path, topic: str) -> list[object]:
    with bagio.BagReader(bag_dir) as bag:
        return [bag.deserialize(m) for m in bag.messages([topic])]


def test_virtual_camera_bag_records_the_path_and_k_v_and_the_view_follows_it(
    tmp_path: Path,
) -> None:
    video = write_video(tmp_path / "v.avi")
    path = CameraPath(pan=AxisPath(amplitude_deg=4, period_s=2), tilt=AxisPath(rate_deg_s=2.0))
    cfg = MakeBagConfig(
        video=video, out=tmp_path / "bag", size=(160, 120), image_format="png", path=path,
        progress=False,
    )  # fmt: skip
    summary = make_bag(cfg)
    assert summary.frames == 40 and summary.fps == 20.0
    K_src = source_intrinsics(W, H, (0, 0, W, H), None)
    assert summary.zoom is not None and summary.zoom > 1.0
    Kv = virtual_intrinsics(K_src, (160, 120), summary.zoom).matrix()
    np.testing.assert_allclose(summary.K, Kv)

    poses = _read(cfg.out, GT_POSE_TOPIC)
    infos = _read(cfg.out, INFO_TOPIC)
    images = _read(cfg.out, COMPRESSED_TOPIC)
    assert len(poses) == len(infos) == len(images) == 40
    for k, (pose, info, image) in enumerate(zip(poses, infos, images, strict=True)):
        t = k / 20.0
        stamp = DEFAULT_START_STAMP_NS + round(k * 1e9 / 20.0)
        for msg in (pose, info, image):
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp  # type: ignore[attr-defined]
        assert pose.header.frame_id == GT_FRAME_ID  # type: ignore[attr-defined]
        o = pose.pose.orientation  # type: ignore[attr-defined]
        R = quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w]))
        np.testing.assert_allclose(R, path.relative_rotation(t), atol=1e-9)
        p = pose.pose.position  # type: ignore[attr-defined]
        assert (p.x, p.y, p.z) == (0.0, 0.0, 0.0)
        np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), Kv)  # type: ignore[attr-defined]
        assert (info.width, info.height) == (160, 120)  # type: ignore[attr-defined]
        assert view_inside(K_src.matrix(), (W, H), Kv, (160, 120), path.orientation(t))
        if k % 5 == 0:  # the source centre's blob is where K_v R_t^T (0, 0, 1) says
            pixels = imageconv.compressed_to_array(image, "bgr8")
            u, v = _centroid(pixels[:, :, 0])
            q = Kv @ path.relative_rotation(t).T @ np.array([0.0, 0.0, 1.0])
            assert (u, v) == pytest.approx((q[0] / q[2], q[1] / q[2]), abs=0.3), k
    # the view really moves: pan 4 deg at t = 0.5 s shifts the blob left by f tan(4 deg)
    assert _centroid(imageconv.compressed_to_array(images[10], "bgr8")[:, :, 0])[0] < 79.5 - 5


def test_frames_are_sampled_at_the_chosen_rate_cropped_and_scaled(tmp_path: Path) -> None:
    video = write_video(tmp_path / "v.avi")  # 20 fps
    cfg = MakeBagConfig(
        video=video, out=tmp_path / "bag", fps=10.0, start_s=0.5, max_frames=5,
        crop=(0, 0, 200, 160), scale=0.5, image_format="rgb8", progress=False,
    )  # fmt: skip
    summary = make_bag(cfg)
    assert summary.frames == 5 and summary.size == (100, 80)
    images = _read(cfg.out, IMAGE_TOPIC)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in images]  # type: ignore[attr-defined]
    assert np.all(np.diff(stamps) == 100_000_000)
    # frame k is source frame 10 + 2k (0.5 s in, every other frame): the red patch says 5 * i
    for k, msg in enumerate(images):
        pixels = imageconv.image_to_array(msg)
        assert pixels.shape == (80, 100, 3)
        red = float(pixels[5:15, 5:15, 0].mean())  # rgb8: red is channel 0
        assert red == pytest.approx(5 * (10 + 2 * k), abs=4), k
        assert float(pixels[5:15, 5:15, 2].mean()) < 4
    (info,) = _read(cfg.out, INFO_TOPIC)[:1]
    K = np.asarray(info.k).reshape(3, 3)  # type: ignore[attr-defined]
    # full-frame default f = hypot(320, 240) = 400 px, halved; the crop keeps the top-left origin
    np.testing.assert_allclose(K[0, 0], 200.0)
    np.testing.assert_allclose(K[:2, 2], [(159.5 + 0.5) * 0.5 - 0.5, (119.5 + 0.5) * 0.5 - 0.5])
    with bagio.BagReader(cfg.out) as bag:
        assert GT_POSE_TOPIC not in bag.topics  # a still camera: no ground truth claimed


def test_duration_limits_the_frames(tmp_path: Path) -> None:
    cfg = MakeBagConfig(
        video=write_video(tmp_path / "v.avi"), out=tmp_path / "bag", fps=10.0, duration_s=1.0,
        image_format="jpeg", progress=False,
    )  # fmt: skip
    assert make_bag(cfg).frames == 10


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--crop", "300,0,100,100"], "does not fit"),
        (["--crop", "1,2,3"], "4 integers"),
        (["--fps", "50"], "above the video's"),
        (["--pan-amp", "5", "--zoom", "1.0"], "leaves the source image"),
        (["--pan-amp", "85"], "turns too far"),
        (["--start", "100"], "no frames after"),
    ],
)
def test_bad_options_exit_1_with_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    video = write_video(tmp_path / "v.avi", n=10)
    rc = cli.main(["make-bag", str(video), "--out", str(tmp_path / "bag"), "--quiet", *extra])
    assert rc == 1
    assert message in capsys.readouterr().err
    assert not (tmp_path / "bag").exists()  # checked before anything is written


def test_missing_unreadable_video_and_existing_output_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "bag")
    assert cli.main(["make-bag", str(tmp_path / "nope.avi"), "--out", out]) == 1
    assert "not found" in capsys.readouterr().err
    junk = tmp_path / "junk.avi"
    junk.write_bytes(np.random.default_rng(0).bytes(5000))
    assert cli.main(["make-bag", str(junk), "--out", out]) == 1
    err = capsys.readouterr().err
    assert "cannot open video" in err or "no readable frames" in err
    (tmp_path / "bag").mkdir()
    video = write_video(tmp_path / "v.avi", n=3)
    assert cli.main(["make-bag", str(video), "--out", out, "--quiet"]) == 1
    assert "exists already" in capsys.readouterr().err


def test_a_degenerate_virtual_camera_is_refused_with_the_focal_it_needs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A +-20 deg pan with a 3 s period at the default focal needs a zoom of about 12 (the
    blurred, non-overlapping bag of the issue): refused, naming a --focal that works; with that
    focal it builds; --allow-degenerate builds it anyway, with a warning."""
    video = write_video(tmp_path / "v.avi", n=30, fps=10.0)
    args = ["make-bag", str(video), "--quiet", "--pan-amp", "20", "--pan-period", "3"]
    assert cli.main([*args, "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err
    assert "degenerate virtual camera" in err and "--focal" in err, err
    assert not (tmp_path / "a").exists()
    import re

    need = float(re.search(r"with --focal (\d+)", err).group(1))  # type: ignore[union-attr]
    assert cli.main([*args, "--focal", f"{need:.0f}", "--out", str(tmp_path / "b")]) == 0
    capsys.readouterr()
    assert cli.main([*args, "--allow-degenerate", "--out", str(tmp_path / "c")]) == 0
    assert "WARNING: degenerate virtual camera" in capsys.readouterr().err


def test_the_tf_mount_takes_the_cameras_height_and_pitch() -> None:
    """vtest's camera looks down from a height; ``--tf-height 3.4 --tf-pitch 21`` says so."""
    import math

    from glamr_core.odometry import base_to_camera

    T = base_to_camera(3.4, 21.0)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, 3.4])
    a = math.radians(21.0)
    # optical z (forward) pitched down in base x-z; x (right) stays base -y; a rotation
    np.testing.assert_allclose(T[:3, 2], [math.cos(a), 0.0, -math.sin(a)], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(base_to_camera(), base_to_camera(1.2, 0.0))


def test_tf_option_writes_the_camera_as_a_robots_tf(tmp_path: Path) -> None:
    import math

    from glamr_core.odometry import OdometryDrift, base_to_camera, tf_camera_evidence

    video = write_video(tmp_path / "v.avi")
    path = CameraPath(pan=AxisPath(amplitude_deg=4, period_s=2), tilt=AxisPath(rate_deg_s=2.0))
    stamps = [DEFAULT_START_STAMP_NS + round(k * 1e9 / 20.0) for k in range(40)]
    for name, drift in (("exact", OdometryDrift(0.0, 0.0)), ("drift", OdometryDrift(0.01, 60.0))):
        cfg = MakeBagConfig(video=video, out=tmp_path / name, size=(160, 120), path=path,
                            image_format="png", progress=False, tf=drift)  # fmt: skip
        make_bag(cfg)
        with bagio.BagReader(cfg.out) as bag:
            assert bag.topics["/tf"].msgcount == 40 and bag.topics["/tf_static"].msgcount == 1
            ev = tf_camera_evidence(bag, stamps, cfg.frame_id)
        R0 = base_to_camera()[:3, :3]
        R = [R0.T @ ev[s][0].T_fixed_camera[:3, :3] for s in stamps]
        if name == "exact":  # the TF camera is the virtual camera, level at the start
            for k, s in enumerate(stamps):
                np.testing.assert_allclose(R[k], path.relative_rotation(k / 20.0), atol=1e-9)
                np.testing.assert_allclose(ev[s][0].T_fixed_camera[:3, 3], [0, 0, 1.2], atol=0.05)
        else:  # 60 deg/min of yaw drift: 39/20 s later the heading is 1.95 deg off
            Rt = path.relative_rotation(39 / 20.0)
            d = R0 @ R[-1] @ Rt.T @ R0.T  # the drift, about odom z
            assert math.degrees(math.atan2(d[1, 0], d[0, 0])) == pytest.approx(1.95, abs=1e-6)
    # the mount: the camera's own height and pitch (vtest's looks down from about 3.4 m)
    cfg = MakeBagConfig(video=video, out=tmp_path / "mounted", size=(160, 120), path=path,
                        image_format="png", progress=False, tf=OdometryDrift(0.0, 0.0),
                        tf_height_m=3.4, tf_pitch_deg=21.0)  # fmt: skip
    make_bag(cfg)
    with bagio.BagReader(cfg.out) as bag:
        ev = tf_camera_evidence(bag, stamps, cfg.frame_id)
    R0 = base_to_camera(3.4, 21.0)[:3, :3]
    for k, s in enumerate(stamps):
        T = ev[s][0].T_fixed_camera
        np.testing.assert_allclose(R0.T @ T[:3, :3], path.relative_rotation(k / 20.0), atol=1e-9)
        np.testing.assert_allclose(T[:3, 3], [0, 0, 3.4], atol=0.05)
