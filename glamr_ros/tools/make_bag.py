"""``glamr make-bag VIDEO --out BAG``: a recorded image bag from a video, optionally seen by a
virtual rotating camera with exact ground truth (docs/make_bag.md).

The bag (rosbag2, storage MCAP, written with glamr_core.bagio; no ROS process needed) holds, at
evenly spaced stamps ``start_stamp + k / fps`` (log time = header stamp, so the bag player's
/clock follows them):

- /camera/image_raw (sensor_msgs/Image rgb8 / bgr8), with ``--format rgb8`` / ``bgr8``; or
  /camera/image_raw/compressed (sensor_msgs/CompressedImage), with ``--format jpeg`` / ``png``;
- /camera/camera_info (sensor_msgs/CameraInfo): K of the output images (K_v if virtual);
- /gt/camera_pose (geometry_msgs/PoseStamped), virtual camera only: ``R_t`` as a quaternion,
  zero position, frame_id ``camera_initial``;
- with ``--tf``: /tf (odom -> base_link, odometry with drift) and /tf_static (base_link ->
  the images' frame), the camera as a robot's TF (glamr_core.odometry);
- /gt/info (std_msgs/String), once at the first stamp: JSON of the source, K, K_v, the path and
  the conventions.

Rotation convention: glamr_core.virtual_camera (``R_t`` = orientation of the camera at frame t in
the frame of the camera at frame 0, OpenCV axes; ``d_0 = R_t d_t``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core import bagio, imageconv
from glamr_core.errors import ConfigError, InputDataError
from glamr_core.geometry import matrix_to_quaternion
from glamr_core.odometry import (
    OdometryDrift,
    RobotTfWriter,
    add_tf_arguments,
    base_to_camera,
    tf_drift,
)
from glamr_core.types import CameraIntrinsics, FloatArray
from glamr_core.virtual_camera import (
    AxisPath,
    CameraPath,
    fit_zoom,
    frame_overlap,
    homography,
    view_inside,
    virtual_intrinsics,
    warp,
)

ImageFormat = Literal["rgb8", "bgr8", "jpeg", "png"]
FORMATS: tuple[ImageFormat, ...] = ("rgb8", "bgr8", "jpeg", "png")
IMAGE_TOPIC = "/camera/image_raw"
COMPRESSED_TOPIC = "/camera/image_raw/compressed"
INFO_TOPIC = "/camera/camera_info"
GT_POSE_TOPIC = "/gt/camera_pose"
GT_INFO_TOPIC = "/gt/info"
GT_FRAME_ID = "camera_initial"
DEFAULT_START_STAMP_NS = 1_700_000_000 * 1_000_000_000
"""Stamp of frame 0 by default (a fixed date, so rebuilt bags are identical)."""


@dataclass(frozen=True)
class MakeBagConfig:
    """What ``glamr make-bag`` writes.

    Attributes:
        video: the source video file (anything OpenCV reads).
        out: the output bag directory (must not exist).
        fps: output frame rate; frames are sampled from the video at this rate (<= the video's
            rate). None = the video's own rate.
        source_fps: the video's frame rate, when its container does not say (None = read it).
        start_s: seconds of video skipped at the start.
        max_frames: stop after this many output frames (None = no limit).
        duration_s: stop after this many seconds of video (None = no limit).
        crop: ``(x, y, width, height)`` in source pixels, applied first (None = whole frame).
        size: output ``(width, height)`` (None = the cropped size times ``scale``).
        scale: output size factor when ``size`` is None.
        image_format: rgb8 / bgr8 (sensor_msgs/Image) or jpeg / png (CompressedImage).
        jpeg_quality: 1-100.
        focal_px: focal length of the full source frame in pixels (None = the project's
            default sqrt(W^2 + H^2), glamr_core.types.CameraIntrinsics.default_for).
        path: the virtual camera's pan/tilt/roll path (a still path = no virtual camera).
        zoom: virtual focal length / source focal length (scaled to the output size); None =
            the smallest zoom keeping the view inside the source image for the whole path.
        virtual: force the virtual camera (and the ground truth) even with a still path.
        frame_id: frame_id of the images and CameraInfo.
        start_stamp_ns: stamp of the first frame.
        progress: show a progress bar.
        tf: also write the camera as a robot's TF with this odometry drift
            (glamr_core.odometry.RobotTfWriter: /tf odom -> base_link, /tf_static base_link ->
            ``frame_id``); the camera starts ``tf_height_m`` above odom's origin, looking
            along odom x pitched down by ``tf_pitch_deg``, and turns by the virtual path (still
            without one).
        tf_height_m: camera height above base_link (and the floor).
        tf_pitch_deg: the camera mount's downward pitch. A video's own camera is usually
            mounted high and looking down (vtest.avi: about 3.4-5.5 m and 15-22 deg, from its
            people's feet): a TF that calls it level at 1.2 m contradicts the image, and stage
            IV, trusting the TF, puts the people where the image does not show them (83 px
            median from stage I's keypoints on a vtest bag, 5.6 px with the mount given).
    """

    video: Path
    out: Path
    fps: float | None = None
    source_fps: float | None = None
    start_s: float = 0.0
    max_frames: int | None = None
    duration_s: float | None = None
    crop: tuple[int, int, int, int] | None = None
    size: tuple[int, int] | None = None
    scale: float = 1.0
    image_format: ImageFormat = "rgb8"
    jpeg_quality: int = 90
    focal_px: float | None = None
    path: CameraPath = field(default_factory=CameraPath)
    zoom: float | None = None
    virtual: bool = False
    allow_degenerate: bool = False
    """Build even when the virtual camera is degenerate (zoom above MAX_ZOOM, consecutive
    frames overlapping less than MIN_OVERLAP)."""
    frame_id: str = "camera_optical"
    start_stamp_ns: int = DEFAULT_START_STAMP_NS
    progress: bool = True
    tf: OdometryDrift | None = None
    tf_height_m: float = 1.2
    tf_pitch_deg: float = 0.0

    @property
    def uses_virtual_camera(self) -> bool:
        return self.virtual or self.path.moves() or self.zoom is not None


@dataclass(frozen=True)
class BagSummary:
    """What :func:`make_bag` wrote."""

    frames: int
    fps: float
    size: tuple[int, int]
    K: FloatArray  # (3, 3) of the output images
    zoom: float | None
    counts: dict[str, int]


class VideoSource:
    """Frames of a video (BGR (H, W, 3) uint8) with its size, rate and length.

    Raises:
        InputDataError: the file is missing, OpenCV cannot open it, or it has no frames.
    """

    def __init__(self, path: Path, fps_override: float | None = None) -> None:
        if not path.is_file():
            raise InputDataError(f"video {path} not found: give the path of a video file")
        self.path = path
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise InputDataError(
                f"OpenCV cannot open video {path}: not a video, or a codec this OpenCV lacks "
                "(convert it, e.g. to MJPEG or H.264 in .avi/.mp4)"
            )
        ok, first_raw = self.cap.read()
        if not ok or first_raw is None:
            raise InputDataError(f"video {path} has no readable frames (empty or corrupt)")
        first: npt.NDArray[np.uint8] = np.asarray(first_raw, dtype=np.uint8)
        self._first: npt.NDArray[np.uint8] | None = first
        self.height, self.width = int(first.shape[0]), int(first.shape[1])
        fps = fps_override or float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        if not (fps > 0 and math.isfinite(fps)):
            raise InputDataError(f"video {path} does not state its frame rate: pass --source-fps")
        self.fps = fps
        count = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.frame_count: int | None = count if count > 0 else None

    def frames(self) -> Iterator[tuple[int, npt.NDArray[np.uint8]]]:
        """``(index, frame)`` for every frame in order (decoding once)."""
        index = 0
        if self._first is not None:
            yield 0, self._first
            self._first = None
            index = 1
        while True:
            ok, frame = self.cap.read()
            if not ok or frame is None:
                return
            yield index, np.asarray(frame, dtype=np.uint8)
            index += 1

    def count_frames(self) -> int:
        """Frames in the file, counted by decoding-free grabs (for containers that lack it)."""
        if self.frame_count is None:
            cap = cv2.VideoCapture(str(self.path))
            n = 0
            while cap.grab():
                n += 1
            cap.release()
            self.frame_count = n
        return self.frame_count

    def close(self) -> None:
        self.cap.release()


def _validate(cfg: MakeBagConfig, src: VideoSource) -> tuple[int, int, int, int]:
    if cfg.image_format not in FORMATS:
        raise ConfigError(f"--format must be one of {FORMATS}, got {cfg.image_format!r}")
    if not 1 <= cfg.jpeg_quality <= 100:
        raise ConfigError(f"--jpeg-quality must be in 1..100, got {cfg.jpeg_quality}")
    if cfg.fps is not None and not cfg.fps > 0:
        raise ConfigError(f"--fps must be > 0, got {cfg.fps}")
    if cfg.fps is not None and cfg.fps > src.fps * (1 + 1e-6):
        raise ConfigError(
            f"--fps {cfg.fps} is above the video's {src.fps:g} fps; frames are sampled, not "
            "invented: choose --fps <= the video rate"
        )
    if cfg.max_frames is not None and cfg.max_frames <= 0:
        raise ConfigError(f"--max-frames must be > 0, got {cfg.max_frames}")
    if cfg.duration_s is not None and not cfg.duration_s > 0:
        raise ConfigError(f"--duration must be > 0, got {cfg.duration_s}")
    if cfg.start_s < 0:
        raise ConfigError(f"--start must be >= 0, got {cfg.start_s}")
    if not cfg.scale > 0:
        raise ConfigError(f"--scale must be > 0, got {cfg.scale}")
    if cfg.zoom is not None and not cfg.zoom > 0:
        raise ConfigError(f"--zoom must be > 0, got {cfg.zoom}")
    if cfg.focal_px is not None and not cfg.focal_px > 0:
        raise ConfigError(f"--focal must be > 0, got {cfg.focal_px}")
    cfg.path.validated()
    crop = cfg.crop or (0, 0, src.width, src.height)
    x, y, w, h = crop
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > src.width or y + h > src.height:
        raise ConfigError(
            f"--crop {x},{y},{w},{h} (x,y,width,height) does not fit in the video's "
            f"{src.width}x{src.height} frames: choose x+width <= {src.width}, "
            f"y+height <= {src.height}, width and height > 0"
        )
    if cfg.size is not None and (cfg.size[0] <= 0 or cfg.size[1] <= 0):
        raise ConfigError(f"--size must be positive WIDTHxHEIGHT, got {cfg.size}")
    return crop


def source_intrinsics(
    width: int, height: int, crop: tuple[int, int, int, int], focal_px: float | None
) -> CameraIntrinsics:
    """K of the cropped source: the full frame's pinhole (centred principal point, focal
    ``focal_px`` or the default sqrt(W^2 + H^2)) with the crop's offset taken off."""
    full = CameraIntrinsics.default_for(width, height)
    f = full.fx if focal_px is None else focal_px
    x, y, w, h = crop
    return CameraIntrinsics(f, f, full.cx - x, full.cy - y, w, h)


def _camera_info(store: Any, header: Any, K: FloatArray, size: tuple[int, int]) -> Any:
    CameraInfo = store.types["sensor_msgs/msg/CameraInfo"]
    RegionOfInterest = store.types["sensor_msgs/msg/RegionOfInterest"]
    P = np.zeros((3, 4))
    P[:, :3] = K
    return CameraInfo(
        header=header,
        height=size[1],
        width=size[0],
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=K.reshape(-1).astype(np.float64),
        r=np.eye(3).reshape(-1),
        p=P.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )


def _header(store: Any, stamp_ns: int, frame_id: str) -> Any:
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=frame_id)


def _pose(store: Any, header: Any, R: FloatArray) -> Any:
    PoseStamped = store.types["geometry_msgs/msg/PoseStamped"]
    Pose = store.types["geometry_msgs/msg/Pose"]
    Point = store.types["geometry_msgs/msg/Point"]
    Quaternion = store.types["geometry_msgs/msg/Quaternion"]
    q = np.asarray(matrix_to_quaternion(R), dtype=np.float64)  # (x, y, z, w), w >= 0
    return PoseStamped(
        header=header,
        pose=Pose(
            position=Point(x=0.0, y=0.0, z=0.0),
            orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        ),
    )


def _image_msg(
    store: Any, header: Any, bgr: npt.NDArray[np.uint8], fmt: ImageFormat, quality: int
) -> Any:
    if fmt in ("jpeg", "png"):
        CompressedImage = store.types["sensor_msgs/msg/CompressedImage"]
        form, data = imageconv.array_to_compressed(bgr, "bgr8", fmt, quality)
        return CompressedImage(header=header, format=form, data=np.frombuffer(data, np.uint8))
    Image = store.types["sensor_msgs/msg/Image"]
    pixels = bgr if fmt == "bgr8" else imageconv.convert_color(bgr, "bgr8", "rgb8")
    f = imageconv.array_to_image(np.ascontiguousarray(pixels), fmt)
    return Image(
        header=header,
        height=f.height,
        width=f.width,
        encoding=f.encoding,
        is_bigendian=0,
        step=f.step,
        data=np.frombuffer(f.data, np.uint8),
    )


def _wanted_indices(cfg: MakeBagConfig, src: VideoSource, fps: float) -> Iterator[tuple[int, int]]:
    """``(k, source index)`` of output frame k, sampled at ``fps`` from ``start_s``."""
    k = 0
    while True:
        if cfg.max_frames is not None and k >= cfg.max_frames:
            return
        t = k / fps
        if cfg.duration_s is not None and t >= cfg.duration_s - 1e-9:
            return
        yield k, round((cfg.start_s + t) * src.fps)
        k += 1


def make_bag(cfg: MakeBagConfig) -> BagSummary:
    """Write the bag described by ``cfg`` (see the module docstring); returns a summary.

    Raises:
        InputDataError: the video is missing/unreadable or ends before the first frame.
        ConfigError: an option is invalid (bad crop, fps above the video's, view leaving the
            source image at the chosen zoom).
        BagError: the output exists or cannot be written.
    """
    src = VideoSource(cfg.video, cfg.source_fps)
    try:
        return _make_bag(cfg, src)
    finally:
        src.close()


MAX_ZOOM = 4.0
"""Above this zoom the virtual images are the source upsampled this many times: blurred."""
MIN_OVERLAP = 0.5
"""Below this share of a frame seen by the previous one, image-based camera motion has little
to match (glamr_core.virtual_camera.frame_overlap)."""


def _degenerate(K_src: CameraIntrinsics, size: tuple[int, int],
                orientations: list[np.ndarray]) -> tuple[float, float] | None:  # fmt: skip
    """(fitted zoom, overlap) of a source focal, or None when no zoom fits."""
    try:
        z = fit_zoom(K_src, size, orientations)
    except ConfigError:
        return None
    return z, frame_overlap(virtual_intrinsics(K_src, size, z).matrix(), size, orientations)


def _check_degenerate(cfg: MakeBagConfig, src: VideoSource, crop: tuple[int, int, int, int],
                      size: tuple[int, int], orientations: list[np.ndarray], zoom: float,
                      K_out: np.ndarray) -> None:  # fmt: skip
    """Refuse (or, with allow_degenerate, warn loudly about) a virtual camera whose zoom blurs
    the images or whose consecutive frames hardly overlap; the message names the source focal
    length (--focal) at which the fitted path would be usable."""
    overlap = frame_overlap(K_out, size, orientations)
    if zoom <= MAX_ZOOM and overlap >= MIN_OVERLAP:
        return
    f0 = source_intrinsics(src.width, src.height, crop, cfg.focal_px).fx
    lo, hi, need = f0 * 0.05, f0, None  # the largest focal (<= f0) that works, by bisection
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        r = _degenerate(source_intrinsics(src.width, src.height, crop, mid), size, orientations)
        if r is not None and r[0] <= MAX_ZOOM and r[1] >= MIN_OVERLAP:
            lo, need = mid, mid
        else:
            hi = mid
    hint = (f"with --focal {need:.0f} (a wider lens than the assumed {f0:.0f} px; pass the "
            "video's real focal length if you know it) the path fits at a usable zoom"
            if need is not None else "no --focal makes it usable")  # fmt: skip
    msg = (f"degenerate virtual camera: zoom {zoom:.2f} (the source upsampled {zoom:.1f}x, "
           f"limit {MAX_ZOOM:g}) and consecutive frames overlapping {100 * overlap:.0f} % "
           f"(limit {100 * MIN_OVERLAP:.0f} %): the path turns too far or too fast for the "
           f"source's field of view; {hint}, or reduce the path's amplitudes / rates")  # fmt: skip
    if not cfg.allow_degenerate:
        raise ConfigError(msg + " (--allow-degenerate builds it anyway)")
    print(f"WARNING: {msg}", file=sys.stderr)


def _make_bag(cfg: MakeBagConfig, src: VideoSource) -> BagSummary:
    crop = _validate(cfg, src)
    fps = cfg.fps or src.fps
    K_src = source_intrinsics(src.width, src.height, crop, cfg.focal_px)
    cx0, cy0, cw, ch = crop
    size = cfg.size or (max(1, round(cw * cfg.scale)), max(1, round(ch * cfg.scale)))

    # How many frames, for the progress bar and the zoom fit.
    total_src = src.count_frames()
    wanted = list(_bounded(_wanted_indices(cfg, src, fps), total_src))
    if not wanted:
        raise InputDataError(
            f"video {cfg.video} has no frames after --start {cfg.start_s:g} s "
            f"({total_src} frames at {src.fps:g} fps)"
        )

    virtual = cfg.uses_virtual_camera
    zoom: float | None = None
    if virtual:
        orientations = [cfg.path.orientation(k / fps) for k, _ in wanted]
        if cfg.zoom is None:
            zoom = fit_zoom(K_src, size, orientations)
        else:
            zoom = cfg.zoom
            Kv_try = virtual_intrinsics(K_src, size, zoom).matrix()
            for (k, _), R in zip(wanted, orientations, strict=True):
                if not view_inside(K_src.matrix(), (cw, ch), Kv_try, size, R):
                    raise ConfigError(
                        f"at --zoom {zoom:g} the virtual view leaves the source image at output "
                        f"frame {k} (t = {k / fps:.2f} s): raise --zoom (or leave it out to fit "
                        "it automatically) or reduce the path's amplitudes"
                    )
        K_out = virtual_intrinsics(K_src, size, zoom).matrix()
        _check_degenerate(cfg, src, crop, size, orientations, zoom, K_out)
    else:
        sx, sy = size[0] / cw, size[1] / ch
        K_out = np.array(
            [
                [K_src.fx * sx, 0.0, (K_src.cx + 0.5) * sx - 0.5],
                [0.0, K_src.fy * sy, (K_src.cy + 0.5) * sy - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )

    store = bagio.typestore()
    compressed = cfg.image_format in ("jpeg", "png")
    image_topic = COMPRESSED_TOPIC if compressed else IMAGE_TOPIC
    info = {
        "tool": "glamr make-bag",
        # video decoding and JPEG/PNG encoding are OpenCV's: the same version rebuilds a bag
        # byte for byte
        "opencv_version": cv2.__version__,
        "source_video": cfg.video.name,
        "source_size": [src.width, src.height],
        "source_fps": src.fps,
        "crop_xywh": list(crop),
        "K_source_cropped": K_src.matrix().tolist(),
        "output_size": list(size),
        "fps": fps,
        "image_format": cfg.image_format,
        "virtual_camera": virtual,
        "zoom": zoom,
        "K_output": K_out.tolist(),
        "path": asdict(cfg.path),
        "gt_pose": (
            f"{GT_POSE_TOPIC}: orientation = R_t, rotation of the camera at frame t relative to "
            f"frame 0 (d_0 = R_t d_t), OpenCV camera axes (x right, y down, z forward), "
            f"quaternion (x, y, z, w); position 0; header.frame_id = {GT_FRAME_ID!r}; "
            "R_src_virt(t) = R_y(pan) R_x(tilt) R_z(roll); H_t = K_v R_src_virt(t)^T K^-1"
            if virtual
            else None
        ),
        "first_source_frame": wanted[0][1],
    }

    need = {i for _, i in wanted}
    by_src = dict((i, k) for k, i in wanted)
    last = max(need)
    bar = _progress(len(wanted), cfg.progress)
    written = 0
    with bagio.BagWriter(cfg.out) as bag:
        bag.add_topic(
            image_topic, f"sensor_msgs/msg/{'CompressedImage' if compressed else 'Image'}"
        )
        bag.add_topic(INFO_TOPIC, "sensor_msgs/msg/CameraInfo")
        bag.add_topic(GT_INFO_TOPIC, "std_msgs/msg/String")
        if virtual:
            bag.add_topic(GT_POSE_TOPIC, "geometry_msgs/msg/PoseStamped")
        robot = None
        if cfg.tf is not None:
            stamps = [cfg.start_stamp_ns + round(k * 1e9 / fps) for k, _ in wanted]
            mount = base_to_camera(cfg.tf_height_m, cfg.tf_pitch_deg)
            T_wc = np.tile(mount, (len(wanted), 1, 1))
            if virtual:
                T_wc[:, :3, :3] = mount[:3, :3] @ np.stack(
                    [cfg.path.relative_rotation(k / fps) for k, _ in wanted])  # fmt: skip
            robot = RobotTfWriter(bag, T_wc, stamps, cfg.tf, cfg.frame_id, mount)
            info["robot_tf"] = {"scale_error": cfg.tf.scale_error,
                                "yaw_drift_deg_per_min": cfg.tf.yaw_drift_deg_per_min,
                                "camera_height_m": cfg.tf_height_m,
                                "camera_pitch_deg": cfg.tf_pitch_deg}  # fmt: skip
        String = store.types["std_msgs/msg/String"]
        bag.write_msg(GT_INFO_TOPIC, cfg.start_stamp_ns, String(data=json.dumps(info, indent=1)))
        for index, frame in src.frames():
            if index > last:
                break
            if index not in need:
                continue
            k = by_src[index]
            stamp = cfg.start_stamp_ns + round(k * 1e9 / fps)
            cropped = frame[cy0 : cy0 + ch, cx0 : cx0 + cw]
            if virtual:
                R_sv = cfg.path.orientation(k / fps)
                out = warp(cropped, homography(K_src.matrix(), K_out, R_sv), size)
            elif size != (cw, ch):
                out = np.asarray(cv2.resize(cropped, size, interpolation=cv2.INTER_AREA), np.uint8)
            else:
                out = np.ascontiguousarray(cropped)
            header = _header(store, stamp, cfg.frame_id)
            if robot is not None:
                robot.write(k)
            bag.write_msg(
                image_topic,
                stamp,
                _image_msg(store, header, out, cfg.image_format, cfg.jpeg_quality),
            )
            bag.write_msg(INFO_TOPIC, stamp, _camera_info(store, header, K_out, size))
            if virtual:
                gt_header = _header(store, stamp, GT_FRAME_ID)
                bag.write_msg(
                    GT_POSE_TOPIC,
                    stamp,
                    _pose(store, gt_header, cfg.path.relative_rotation(k / fps)),
                )
            written += 1
            bar.update(1)
        counts = dict(bag.counts)
    bar.close()
    if written == 0:
        raise InputDataError(f"video {cfg.video} ended before the first wanted frame")
    return BagSummary(written, fps, size, K_out, zoom, counts)


def _bounded(it: Iterator[tuple[int, int]], total: int) -> Iterator[tuple[int, int]]:
    for k, i in it:
        if i >= total:
            return
        yield k, i


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc="make-bag", unit="frame", mininterval=0.5, file=sys.stderr)


# -- CLI ----------------------------------------------------------------------------------------


def _ints(text: str, n: int, sep: str, what: str) -> tuple[int, ...]:
    try:
        parts = tuple(int(p) for p in text.split(sep))
    except ValueError as err:
        raise ConfigError(
            f"{what} must be {n} integers separated by {sep!r}, got {text!r}"
        ) from err
    if len(parts) != n:
        raise ConfigError(f"{what} must be {n} integers separated by {sep!r}, got {text!r}")
    return parts


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", type=Path, help="source video (any format OpenCV reads)")
    parser.add_argument("--out", "-o", type=Path, required=True, help="output bag directory (new)")
    g = parser.add_argument_group("frames")
    g.add_argument(
        "--fps", type=float, default=None, help="output rate (<= video rate; default: the video's)"
    )
    g.add_argument(
        "--source-fps", type=float, default=None, help="the video's rate if its file lacks it"
    )
    g.add_argument("--start", type=float, default=0.0, help="seconds of video to skip")
    g.add_argument("--max-frames", type=int, default=None, help="stop after N output frames")
    g.add_argument("--duration", type=float, default=None, help="stop after S seconds of video")
    g.add_argument("--crop", default=None, metavar="X,Y,W,H", help="crop (source pixels) first")
    g.add_argument(
        "--size", default=None, metavar="WxH", help="output size (default: crop x scale)"
    )
    g.add_argument("--scale", type=float, default=1.0, help="output size factor (without --size)")
    g.add_argument(
        "--format",
        choices=FORMATS,
        default="rgb8",
        help="rgb8/bgr8 Image, jpeg/png CompressedImage",
    )
    g.add_argument("--jpeg-quality", type=int, default=90)
    g.add_argument("--frame-id", default="camera_optical", help="frame_id of images and CameraInfo")
    g.add_argument(
        "--start-stamp",
        type=float,
        default=DEFAULT_START_STAMP_NS / 1e9,
        help="stamp of frame 0, s since the epoch (default fixed, so bags are reproducible)",
    )
    v = parser.add_argument_group(
        "virtual camera",
        "angle(t) = offset + amp * sin(2 pi t / period) + rate * t (degrees); pan about the "
        "camera's y axis (+ = right), tilt about x (+ = up), roll about the optical axis "
        "(+ = clockwise seen from behind). Any moving axis turns the virtual camera on.",
    )
    for axis in ("pan", "tilt", "roll"):
        v.add_argument(f"--{axis}-amp", type=float, default=0.0, help=f"{axis} amplitude, deg")
        v.add_argument(f"--{axis}-period", type=float, default=10.0, help=f"{axis} period, s")
        v.add_argument(f"--{axis}-rate", type=float, default=0.0, help=f"{axis} rate, deg/s")
        v.add_argument(f"--{axis}-offset", type=float, default=0.0, help=f"{axis} at t=0, deg")
    v.add_argument(
        "--zoom", type=float, default=None, help="K_v focal / source focal (default: fit)"
    )
    v.add_argument(
        "--focal", type=float, default=None, help="source focal length px (default sqrt(W^2+H^2))"
    )
    v.add_argument(
        "--virtual", action="store_true", help="virtual camera + ground truth even if still"
    )
    v.add_argument(
        "--allow-degenerate", action="store_true",
        help=f"build even if the zoom exceeds {MAX_ZOOM:g} or consecutive frames overlap less "
             f"than {100 * MIN_OVERLAP:.0f} %% (refused otherwise, with the --focal that fits)",
    )  # fmt: skip
    add_tf_arguments(parser)
    parser.add_argument("--tf-height", type=float, default=1.2,
                        help="with --tf: camera height above base_link (the floor), m")  # fmt: skip
    parser.add_argument(
        "--tf-pitch", type=float, default=0.0,
        help="with --tf: the camera mount's downward pitch, deg. Give the video camera's own "
             "mount (height and pitch): a TF that calls it level at 1.2 m contradicts the "
             "image. `glamr run` on the bag made without --tf prints stage I's estimate "
             "('stage I: H m, P deg')",
    )  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> MakeBagConfig:
    """The :class:`MakeBagConfig` for parsed ``glamr make-bag`` arguments."""

    def axis(name: str) -> AxisPath:
        return AxisPath(
            amplitude_deg=getattr(args, f"{name}_amp"),
            period_s=getattr(args, f"{name}_period"),
            rate_deg_s=getattr(args, f"{name}_rate"),
            offset_deg=getattr(args, f"{name}_offset"),
        )

    crop = _ints(args.crop, 4, ",", "--crop") if args.crop else None
    size = _ints(args.size.lower(), 2, "x", "--size") if args.size else None
    return MakeBagConfig(
        video=args.video,
        out=args.out,
        fps=args.fps,
        source_fps=args.source_fps,
        start_s=args.start,
        max_frames=args.max_frames,
        duration_s=args.duration,
        crop=crop,  # type: ignore[arg-type]
        size=size,  # type: ignore[arg-type]
        scale=args.scale,
        image_format=args.format,
        jpeg_quality=args.jpeg_quality,
        focal_px=args.focal,
        path=CameraPath(axis("pan"), axis("tilt"), axis("roll")),
        zoom=args.zoom,
        virtual=args.virtual,
        allow_degenerate=args.allow_degenerate,
        frame_id=args.frame_id,
        start_stamp_ns=round(args.start_stamp * 1e9),
        progress=not args.quiet,
        tf=tf_drift(args),
        tf_height_m=args.tf_height,
        tf_pitch_deg=args.tf_pitch,
    )


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    if cfg.tf is not None and cfg.tf_pitch_deg == 0.0:
        print(f"make-bag: note: the TF calls the camera level, {cfg.tf_height_m:g} m above the "
              "floor; if the video's camera is mounted otherwise (most are higher, looking "
              "down), give its --tf-height and --tf-pitch, or stage IV will trust a TF the "
              "image contradicts", file=sys.stderr)  # fmt: skip
    summary = make_bag(cfg)
    zoom = f", zoom {summary.zoom:.4f}" if summary.zoom is not None else ""
    print(
        f"{summary.frames} frames at {summary.fps:g} fps, {summary.size[0]}x{summary.size[1]}"
        f"{zoom}, fx {summary.K[0, 0]:.2f} px -> {args.out} ({summary.counts})"
    )
    return 0
