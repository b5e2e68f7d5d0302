"""What ``glamr run`` writes besides the output bag: summary, top-down plot, overlay video.

All three read world-frame results as :class:`~glamr_core.types.FrameWorldPoses` (from a result
bag: glamr_core.synth.bags.read_result_bag), nothing ROS:

- :func:`camera_rotation_errors`: per frame, the angle (degrees) between the estimated camera
  rotation relative to the first frame, ``R_0^T R_t`` (both ``R_world_cam``), and a ground truth
  ``R_t`` given in the first camera's frame (the virtual camera of glamr make-bag).
- :func:`plot_top_down`: PNG (matplotlib, Agg) of every person's pelvis xy and the camera
  centre xy (with its viewing direction every second), world frame, metres.
- :func:`write_overlay_video`: the committed bodies reprojected into each image (skeleton lines
  through T_world_cam^-1 and the intrinsics), mp4 (mp4v) or, if OpenCV cannot write that, avi
  (MJPG); frames without an image get a black canvas.
"""

from __future__ import annotations

import colorsys
import re
import zlib
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core.types import SMPL_PARENTS, CameraIntrinsics, FrameWorldPoses

FloatArray = npt.NDArray[np.float64]


def colour_bgr(track_id: str) -> tuple[int, int, int]:
    """A stable colour per id (same hue as the RViz markers)."""
    h = (zlib.crc32(track_id.encode()) % 360) / 360.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.8, 0.95)
    return int(255 * b), int(255 * g), int(255 * r)


def camera_rotation_errors(
    estimated: Sequence[FloatArray], ground_truth: Sequence[FloatArray]
) -> FloatArray:
    """Angles (deg, (T,)) between ``R_0^T R_t`` of the estimated T_world_cam (T, 4, 4) and the
    ground-truth relative rotations R_t (T, 3, 3), frame 0 = the first of each list."""
    E = np.asarray(estimated, dtype=np.float64)[:, :3, :3]
    G = np.asarray(ground_truth, dtype=np.float64)
    rel = np.einsum("ji,tjk->tik", E[0], E)
    G_rel = np.einsum("ji,tjk->tik", G[0], G)
    d = np.einsum("tji,tjk->tik", rel, G_rel)
    cos = np.clip((np.trace(d, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    out: FloatArray = np.degrees(np.arccos(cos))
    return out


def _natural_key(track_id: str) -> tuple[object, ...]:
    """Sort key: "2" before "10", "p2" before "p10"."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", track_id))


def plot_top_down(frames: Sequence[FrameWorldPoses], path: Path, title: str = "") -> Path:
    """Top-down PNG of the people's pelvis tracks and the camera path (world xy, metres)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    tracks: dict[str, list[FloatArray]] = {}
    seen: dict[str, list[bool]] = {}
    for f in frames:
        for h in f.humans:
            tracks.setdefault(h.track_id, []).append(np.asarray(h.root_position))
            seen.setdefault(h.track_id, []).append(bool(h.observed))
    for pid in sorted(tracks, key=_natural_key):
        p = np.stack(tracks[pid])
        b, g, r = colour_bgr(pid)
        c = (r / 255, g / 255, b / 255)
        # the whole path dotted; solid between frames in which the person was seen
        ax.plot(p[:, 0], p[:, 1], ":", color=c, lw=1.0)
        obs = np.asarray(seen[pid])
        solid = p[:, :2].copy()
        solid[~obs] = np.nan
        ax.plot(solid[:, 0], solid[:, 1], "-", color=c, lw=1.5, label=f"person {pid}")
        ax.plot(p[0, 0], p[0, 1], "o", color=c, ms=4)
    if frames:
        T = np.stack([f.T_world_cam for f in frames])
        ax.plot(T[:, 0, 3], T[:, 1, 3], "k-", lw=2, label="camera")
        step = max(1, len(T) // 20)
        for k in range(0, len(T), step):
            z = T[k, :3, 2]
            ax.arrow(T[k, 0, 3], T[k, 1, 3], 0.4 * z[0], 0.4 * z[1], head_width=0.08,
                     color="k", alpha=0.5, length_includes_head=True)  # fmt: skip
    pts_all = [np.stack(v)[:, :2] for v in tracks.values()]
    if frames:
        pts_all.append(np.stack([f.T_world_cam[:2, 3] for f in frames]))
    xy = np.concatenate(pts_all) if pts_all else np.zeros((0, 2))
    xy = xy[np.all(np.isfinite(xy), axis=1)]  # a frame without a camera pose is all NaN
    if len(xy):  # robust limits: a person solved far off must not squash the plot
        lo, hi = np.percentile(xy, 10, axis=0), np.percentile(xy, 90, axis=0)
        pad = 0.5 * (hi - lo) + 3.0
        lo, hi = lo - pad, hi + pad
        outside = int(np.sum(np.any((xy < lo) | (xy > hi), axis=1)))
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        if outside:
            ax.text(0.01, 0.01, f"{outside} points outside the view", transform=ax.transAxes,
                    fontsize=8)  # fmt: skip
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("world x (m)")
    ax.set_ylabel("world y (m)")
    ax.grid(True, alpha=0.3)
    ax.set_title(title or "people and camera, top-down (world frame, z up)")
    ax.text(0.99, 0.01, "solid: seen, dotted: infilled, dot: first frame", ha="right",
            va="bottom", transform=ax.transAxes, fontsize=7, alpha=0.7)  # fmt: skip
    entries = len(tracks) + bool(frames)  # the people and the camera
    if entries <= 13:
        ax.legend(loc="best", fontsize=8)
    else:  # a crowd: beside the plot, in columns of up to 25, so no path is covered
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7, borderaxespad=0.0,
                  ncol=-(-entries // 25))  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def project_joints(
    joints_world: FloatArray, T_world_cam: FloatArray, intr: CameraIntrinsics
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Pixels (24, 2) of world joints (24, 3) and whether each is in front of the camera."""
    T_cw = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    xc = joints_world @ T_cw[:3, :3].T + T_cw[:3, 3]
    front = xc[:, 2] > 0.05
    z = np.where(front, xc[:, 2], 1.0)
    uv = np.stack([intr.fx * xc[:, 0] / z + intr.cx, intr.fy * xc[:, 1] / z + intr.cy], 1)
    return uv, front


Box = tuple[int, int, int, int]
"""x0, y0, x1, y1 of a label, pixels."""


def place_label(anchor: tuple[int, int], size: tuple[int, int], taken: list[Box],
                image_size: tuple[int, int]) -> tuple[int, int]:  # fmt: skip
    """Where a label of ``size`` (w, h) goes near ``anchor`` (a head, in pixels): the first
    of the spots around it (above right, then further above / below, then the same on the left)
    that covers no label in ``taken`` and stays in the image. When every spot is taken, the
    spot in the image that covers the least label area (the first spot if none is in the
    image). Returns the text origin (bottom left) and appends its box to ``taken``."""
    w, h = size
    x, y = anchor
    W, H = image_size
    spots: list[tuple[int, int]] = []
    for left in (x + 4, x - 4 - w):
        spots.append((left, y - 8))
        for k in range(1, 6):
            spots += [(left, y - 8 - k * (h + 4)), (left, y + 8 + h + (k - 1) * (h + 4))]

    def box(o: tuple[int, int]) -> Box:
        return (o[0], o[1] - h, o[0] + w, o[1] + 3)

    def inside(b: Box) -> bool:
        return b[0] >= 0 and b[1] >= 0 and b[2] <= W and b[3] <= H

    def covered(b: Box) -> int:
        return sum(max(0, min(b[2], t[2]) - max(b[0], t[0]))
                   * max(0, min(b[3], t[3]) - max(b[1], t[1])) for t in taken)  # fmt: skip

    in_image = [o for o in spots if inside(box(o))]
    origin = min(in_image, key=lambda o: covered(box(o))) if in_image else spots[0]
    taken.append(box(origin))
    return origin


def draw_bodies(image: npt.NDArray[np.uint8], frame: FrameWorldPoses, intr: CameraIntrinsics
                ) -> npt.NDArray[np.uint8]:  # fmt: skip
    """Draw every person's reprojected skeleton on a BGR image (in place; returned): thick
    lines for people seen in this frame, thin ones for infilled people, each labelled by its
    track id near the head (labels placed so they do not cover each other)."""
    taken: list[Box] = []
    labels: list[tuple[bool, str, tuple[int, int], tuple[int, int, int]]] = []
    for h in frame.humans:
        uv, front = project_joints(np.asarray(h.joints), frame.T_world_cam, intr)
        col = colour_bgr(h.track_id)
        thick = 2 if h.observed else 1
        for j, p in enumerate(SMPL_PARENTS):
            if p < 0 or not (front[j] and front[p]):
                continue
            a = tuple(round(x) for x in uv[j])
            b = tuple(round(x) for x in uv[p])
            cv2.line(image, a, b, col, thick, cv2.LINE_AA)  # type: ignore[arg-type]
        if front[15] and np.isfinite(uv[15]).all():
            x, y = (round(v) for v in uv[15])
            text = h.track_id if h.observed else f"{h.track_id} (infilled)"
            labels.append((bool(h.observed), text, (x, y), col))
    # seen people's labels first: they get the spots next to their heads
    for _, text, anchor, col in sorted(labels, key=lambda t: not t[0]):
        (w, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        org = place_label(anchor, (w, th), taken, (image.shape[1], image.shape[0]))
        cv2.putText(image, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
    return image


def open_video(path: Path, fps: float, size: tuple[int, int]) -> tuple[cv2.VideoWriter, Path]:
    """An OpenCV writer for ``path`` (.mp4, mp4v); falls back to .avi (MJPG)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, size)
    if w.isOpened():
        return w, path
    avi = path.with_suffix(".avi")
    w = cv2.VideoWriter(str(avi), cv2.VideoWriter.fourcc(*"MJPG"), fps, size)
    return w, avi


def write_overlay_video(
    frames: Sequence[FrameWorldPoses],
    intr: CameraIntrinsics,
    images: Callable[[], Iterable[tuple[int, npt.NDArray[np.uint8]]]] | None,
    path: Path,
    fps: float,
) -> Path | None:
    """Overlay video of ``frames`` on ``images()`` ((stamp_ns, BGR image) in time order; None =
    black canvases). Returns the written file (None when there is nothing to write)."""
    if not frames:
        return None
    size = (int(intr.width), int(intr.height))
    writer, out = open_video(path, fps, size)
    by_stamp = {f.stamp_ns: f for f in frames}
    try:
        if images is None:
            for f in frames:
                canvas = np.zeros((size[1], size[0], 3), np.uint8)
                writer.write(draw_bodies(canvas, f, intr))
        else:
            for stamp, img in images():
                res = by_stamp.get(stamp)
                pix = np.ascontiguousarray(img)
                if pix.shape[1] != size[0] or pix.shape[0] != size[1]:
                    pix = np.asarray(cv2.resize(pix, size), dtype=np.uint8)
                if res is not None:
                    draw_bodies(pix, res, intr)
                writer.write(pix)
    finally:
        writer.release()
    return out


def rotation_matrix(q_xyzw: FloatArray) -> FloatArray:
    """(3, 3) from a quaternion (x, y, z, w)."""
    return np.asarray(geo.quaternion_to_matrix(np.asarray(q_xyzw, dtype=np.float64)))
