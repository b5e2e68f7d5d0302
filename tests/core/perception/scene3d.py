"""A small textured 3D scene rendered by ray casting, for camera-motion tests: a ground plane,
a far wall and boards at 4-15 m, each with its own noise texture, seen by a pinhole camera at
any pose (a pure rotation and a translation give genuinely different images: parallax)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from glamr_core.types import CameraIntrinsics


def texture(seed: int, w: int, h: int, scales: tuple[int, ...] = (2, 6, 18)) -> np.ndarray:
    """A grey multi-scale noise texture (float32, 0-255): noise at each scale (px), summed."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for s in scales:
        n = rng.random((h // s + 2, w // s + 2)).astype(np.float32)
        img += cv2.resize(n, (w, h), interpolation=cv2.INTER_CUBIC)
    out: np.ndarray = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)
    return out


@dataclass
class Plane:
    origin: np.ndarray  # (3,) a corner
    u: np.ndarray  # (3,) unit edge direction
    v: np.ndarray  # (3,) unit edge direction, orthogonal to u
    size: tuple[float, float]  # extent along u, v (m)
    tex: np.ndarray  # (th, tw) float32


def default_scene(seed: int = 0) -> list[Plane]:
    """OpenCV world axes (x right, y down, z forward) of the first camera at the origin."""
    rng = np.random.default_rng(seed)
    ex, ey, ez = np.eye(3)
    planes = [
        Plane(np.array([-30.0, 1.6, 1.0]), ex, ez, (60.0, 60.0), texture(seed + 1, 1500, 1500)),
        Plane(np.array([-40.0, -20.0, 45.0]), ex, ey, (80.0, 21.6), texture(seed + 2, 1600, 432)),
    ]
    for i in range(7):
        z = rng.uniform(4.0, 15.0)
        x = rng.uniform(-0.5, 0.5) * z
        w, h = rng.uniform(0.8, 2.0), rng.uniform(1.0, 2.5)
        planes.append(Plane(np.array([x, 1.6 - h, z]), ex, ey, (w, h),
                            texture(seed + 10 + i, 200, 250)))  # fmt: skip
    return planes


def render(planes: list[Plane], K: CameraIntrinsics, R_wc: np.ndarray, c: np.ndarray
           ) -> np.ndarray:  # fmt: skip
    """(H, W) uint8 image of the scene from a camera with rotation R_wc (camera -> world) and
    centre c (world)."""
    H, W = K.height, K.width
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    d = np.stack([(xs - K.cx) / K.fx, (ys - K.cy) / K.fy, np.ones_like(xs)], -1) @ R_wc.T
    depth = np.full((H, W), np.inf)
    img = np.full((H, W), 90.0, np.float32)
    for p in planes:
        n = np.cross(p.u, p.v)
        den = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((p.origin - c) @ n) / den
        X = c + s[..., None] * d
        a, b = (X - p.origin) @ p.u, (X - p.origin) @ p.v
        hit = (s > 0) & (a >= 0) & (a < p.size[0]) & (b >= 0) & (b < p.size[1]) & (s < depth)
        th, tw = p.tex.shape
        mx = (a / p.size[0] * tw).astype(np.float32)
        my = (b / p.size[1] * th).astype(np.float32)
        val = cv2.remap(p.tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        img = np.where(hit, val, img)
        depth = np.where(hit, s, depth)
    return np.clip(img, 0, 255).astype(np.uint8)


def rot(aa: np.ndarray | list[float]) -> np.ndarray:
    return np.asarray(cv2.Rodrigues(np.asarray(aa, np.float64).reshape(3, 1))[0])
