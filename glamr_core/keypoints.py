"""Keypoint sets and their relation to the SMPL body: SMPL -> COCO-17 / OpenPose-18 /
BlazePose-33 / SMPL-24, and BlazePose-33 -> SMPL joint targets.

Public API:

- :func:`keypoint_names` (format) -> names; :func:`keypoint_weights` (format, with_vertices)
  -> (K,) reliability weights in [0, 1] (how well the SMPL-derived point matches what a 2D
  detector reports for that name; use them to weight E_2D residuals).
- :func:`smpl_to_keypoints` (format, joints (..., 24, 3), vertices (..., V, 3) | None,
  landmarks) -> (..., K, 3): the 3D points whose projections are compared with detected
  keypoints. numpy or torch (differentiable, batched).
- :func:`smpl_targets_from_blazepose` (world (..., 33, 3), rest (24, 3)) -> (..., 24, 3):
  the reverse mapping stage I uses to turn BlazePose's 3D world landmarks into SMPL joint
  targets (approximations listed in its docstring).
- :data:`KEYPOINT_SOURCES`: for every set, which SMPL joint / vertex / combination gives each
  keypoint (also printed in docs/body_model.md).

Orders: COCO-17 is the COCO order; OpenPose-18 is the REP-155 ``hri_msgs/Skeleton2D`` order
(NOSE, NECK, R_SHOULDER, R_ELBOW, R_WRIST, L_SHOULDER, L_ELBOW, L_WRIST, R_HIP, R_KNEE,
R_ANKLE, L_HIP, L_KNEE, L_ANKLE, R_EYE, L_EYE, R_EAR, L_EAR); BlazePose-33 is MediaPipe's
order (glamr_core.perception.landmarks.BLAZEPOSE_NAMES).

Where a keypoint lies on the skin (nose, eyes, ears, mouth corners, heels, toe tips) it comes
from a landmark vertex of the body model when vertices are given (``BodyModel.landmarks``
names them; the default model has all, the official SMPL topology all but the mouth corners),
else from an approximation built from joints only: a fixed offset in a head frame (neck->head,
shoulder line) or foot frame (ankle->foot, knee->ankle) measured on the default model, in
units of that frame's bone length. BlazePose's hand points are knuckles, taken from SMPL's hand
joint (pinky, index) and the wrist-hand segment (thumb). Approximations carry lower weights.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple, TypeVar

import numpy as np
import torch
from torch import Tensor

from glamr_core.body_model_builder import JOINTS, LANDMARKS
from glamr_core.errors import InputDataError
from glamr_core.types import SMPL_JOINT_NAMES, KeypointFormat

ArrayT = TypeVar("ArrayT", np.ndarray, Tensor)  # type: ignore[type-arg]

COCO17_NAMES: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip
OPENPOSE18_NAMES: tuple[str, ...] = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
    "left_elbow", "left_wrist", "right_hip", "right_knee", "right_ankle", "left_hip",
    "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear", "left_ear",
)  # fmt: skip
BLAZEPOSE33_NAMES: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
    "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
    "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
    "right_heel", "left_foot_index", "right_foot_index",
)  # fmt: skip

_J = {n: i for i, n in enumerate(SMPL_JOINT_NAMES)}

# Skin points (landmark vertices of the default model) expressed in a local frame built from
# joints only, so that they can be approximated when no vertices are available:
# name -> (frame, landmark vertex name). A frame is (origin joint, primary axis (from, to),
# secondary axis (from, to)); coordinates are in units of the primary axis length, measured once
# on the default model's rest geometry (glamr_core.body_model_builder).
_FRAMES: dict[str, tuple[str, tuple[str, str], tuple[str, str]]] = {
    "head": ("head", ("neck", "head"), ("right_shoulder", "left_shoulder")),
    "left_foot": ("left_ankle", ("left_ankle", "left_foot"), ("left_knee", "left_ankle")),
    "right_foot": ("right_ankle", ("right_ankle", "right_foot"), ("right_knee", "right_ankle")),
}
_SKIN: dict[str, tuple[str, str]] = {
    **{n: ("head", n) for n in ("nose", "left_eye", "right_eye", "left_ear", "right_ear")},
    "mouth_left": ("head", "mouth_left"),
    "mouth_right": ("head", "mouth_right"),
    "left_heel": ("left_foot", "left_heel"),
    "right_heel": ("right_foot", "right_heel"),
    "left_foot_index": ("left_foot", "left_big_toe"),
    "right_foot_index": ("right_foot", "right_big_toe"),
}


def _normalize(v: Tensor) -> Tensor:
    return v / torch.sqrt((v * v).sum(-1, keepdim=True).clamp_min(1e-12))


def _frame(p: Mapping[str, Tensor], name: str) -> tuple[Tensor, Tensor, Tensor]:
    """(origin (..., 3), axes (..., 3, 3) as columns, unit (..., 1)) of a joint frame."""
    origin, (a0, a1), (b0, b1) = _FRAMES[name]
    prim = p[a1] - p[a0]
    unit = torch.sqrt((prim * prim).sum(-1, keepdim=True).clamp_min(1e-12))
    e1 = prim / unit
    sec = p[b1] - p[b0]
    e2 = _normalize(sec - (sec * e1).sum(-1, keepdim=True) * e1)
    e3 = torch.linalg.cross(e1, e2)
    return p[origin], torch.stack([e1, e2, e3], -1), unit


def _skin_offsets() -> dict[str, Tensor]:
    rest = {n: torch.tensor(v, dtype=torch.float64) for n, v in JOINTS.items()}
    out = {}
    for name, (frame, vertex) in _SKIN.items():
        origin, axes, unit = _frame(rest, frame)
        local = axes.T @ (torch.tensor(LANDMARKS[vertex][0], dtype=torch.float64) - origin)
        out[name] = local / unit
    return out


_SKIN_OFFSETS = _skin_offsets()


class _Point(NamedTuple):
    """How one named point is made: from a landmark vertex if the model has it, else joints."""

    vertex: str | None  # landmark vertex name it needs, None = joints only
    with_vertex: str  # description when the vertex is used
    from_joints: str  # description of the joints-only approximation
    weight_vertex: float
    weight_joints: float


_POINTS: dict[str, _Point] = {
    n: _Point(None, f"joint {n}", f"joint {n}", 1.0, 1.0) for n in SMPL_JOINT_NAMES
}
for _side in ("left", "right"):
    _POINTS[f"{_side}_shoulder"] = _Point(
        None, f"joint {_side}_shoulder", f"joint {_side}_shoulder", 0.8, 0.8
    )
    # detectors put the hip keypoint higher and more lateral than SMPL's hip joint centre
    _POINTS[f"{_side}_hip"] = _Point(None, f"joint {_side}_hip", f"joint {_side}_hip", 0.5, 0.5)
for _n, (_fr, _v) in _SKIN.items():
    _POINTS[_n] = _Point(
        _v, f"vertex {_v}", f"fixed offset in the {_fr} frame of the joints", 0.8, 0.4
    )
for _side in ("left", "right"):
    for _io, _dir in (("inner", "towards"), ("outer", "away from")):
        _POINTS[f"{_side}_eye_{_io}"] = _Point(
            f"{_side}_eye",
            f"{_side} eye +- 35 % of half the eye distance, {_dir} the midline",
            "same, from the approximate eyes", 0.6, 0.3,
        )  # fmt: skip
    for _f in ("pinky", "index"):
        _POINTS[f"{_side}_{_f}"] = _Point(
            None, f"joint {_side}_hand (first knuckles)", f"joint {_side}_hand", 0.5, 0.5
        )
    _POINTS[f"{_side}_thumb"] = _Point(
        None, f"wrist + 0.6 x ({_side}_hand - wrist)", "same", 0.3, 0.3
    )
_POINTS["neck_openpose"] = _Point(None, "midpoint of the shoulder joints", "same", 0.7, 0.7)

_SET_NAMES: dict[KeypointFormat, tuple[str, ...]] = {
    KeypointFormat.COCO17: COCO17_NAMES,
    KeypointFormat.OPENPOSE18: OPENPOSE18_NAMES,
    KeypointFormat.BLAZEPOSE33: BLAZEPOSE33_NAMES,
    KeypointFormat.SMPL24: SMPL_JOINT_NAMES,
}


def _point_key(fmt: KeypointFormat, name: str) -> str:
    if fmt == KeypointFormat.SMPL24:
        return name
    if name == "neck":
        return "neck_openpose"
    return name


#: format -> per keypoint (name, source with the landmark vertex, source from joints only).
KEYPOINT_SOURCES: dict[KeypointFormat, tuple[tuple[str, str, str], ...]] = {
    fmt: tuple(
        (n, _POINTS[_point_key(fmt, n)].with_vertex, _POINTS[_point_key(fmt, n)].from_joints)
        for n in names
    )
    for fmt, names in _SET_NAMES.items()
}


def keypoint_names(fmt: KeypointFormat) -> tuple[str, ...]:
    """Names of a keypoint set, in its order."""
    return _SET_NAMES[KeypointFormat(fmt)]


def keypoint_weights(fmt: KeypointFormat, landmarks: Mapping[str, int] | None = None) -> np.ndarray:  # type: ignore[type-arg]
    """(K,) reliability weights of the SMPL-derived points of a set (see module doc).

    ``landmarks``: the landmark vertices that will be passed to :func:`smpl_to_keypoints`
    (``BodyModel.landmarks``); None = joints only (approximations, lower weights).
    """
    fmt = KeypointFormat(fmt)
    have = landmarks or {}
    out = []
    for n in _SET_NAMES[fmt]:
        pt = _POINTS[_point_key(fmt, n)]
        out.append(
            pt.weight_vertex if pt.vertex is not None and pt.vertex in have else pt.weight_joints
        )
    return np.array(out)


# --------------------------------------------------------------------------------------------
# SMPL -> keypoints


def _named_points(
    joints: Tensor, vertices: Tensor | None, landmarks: Mapping[str, int]
) -> dict[str, Tensor]:
    p: dict[str, Tensor] = {n: joints[..., i, :] for n, i in _J.items()}

    def vertex(name: str) -> Tensor | None:
        if vertices is None or name not in landmarks:
            return None
        return vertices[..., landmarks[name], :]

    frames: dict[str, tuple[Tensor, Tensor, Tensor]] = {}
    for name, (frame, vname) in _SKIN.items():
        v = vertex(vname)
        if v is not None:
            p[name] = v
            continue
        if frame not in frames:
            frames[frame] = _frame(p, frame)
        origin, axes, unit = frames[frame]
        local = _SKIN_OFFSETS[name].to(dtype=joints.dtype, device=joints.device)
        p[name] = origin + unit * (axes @ local)
    _derived_points(p)
    return p


def _derived_points(p: dict[str, ArrayT]) -> None:
    """The points made from others by plain arithmetic (torch or numpy alike), added to ``p``:
    the inner / outer eye corners, the hand landmarks and OpenPose's neck."""
    half = (p["left_eye"] - p["right_eye"]) / 2
    p["left_eye_inner"] = p["left_eye"] - 0.35 * half
    p["left_eye_outer"] = p["left_eye"] + 0.35 * half
    p["right_eye_inner"] = p["right_eye"] + 0.35 * half
    p["right_eye_outer"] = p["right_eye"] - 0.35 * half
    for side in ("left", "right"):
        # BlazePose's pinky / index landmarks are the first knuckles (SMPL's hand joint), the
        # thumb landmark the thumb's second knuckle (about halfway from wrist to hand joint)
        wrist, hand = p[f"{side}_wrist"], p[f"{side}_hand"]
        p[f"{side}_pinky"] = hand
        p[f"{side}_index"] = hand
        p[f"{side}_thumb"] = wrist + 0.6 * (hand - wrist)
    p["neck_openpose"] = (p["left_shoulder"] + p["right_shoulder"]) / 2


def smpl_to_keypoints(
    fmt: KeypointFormat,
    joints: ArrayT,
    vertices: ArrayT | None = None,
    landmarks: Mapping[str, int] | None = None,
) -> ArrayT:
    """3D keypoints (..., K, 3) of set ``fmt`` from SMPL joints (..., 24, 3) and optionally
    vertices (..., V, 3) with ``landmarks`` (name -> vertex id, ``BodyModel.landmarks``).
    Works in any frame (project the result with glamr_core.geometry.project_points)."""
    fmt = KeypointFormat(fmt)
    out = _smpl_to_keypoints(
        fmt, _tensor(joints), None if vertices is None else _tensor(vertices), landmarks
    )
    if isinstance(joints, Tensor):
        return out
    arr: ArrayT = out.detach().cpu().numpy()
    return arr


def _tensor(x: np.ndarray | Tensor) -> Tensor:  # type: ignore[type-arg]
    return x if isinstance(x, Tensor) else torch.as_tensor(np.asarray(x, dtype=np.float64))


def _smpl_to_keypoints(
    fmt: KeypointFormat, jt: Tensor, vt: Tensor | None, landmarks: Mapping[str, int] | None
) -> Tensor:
    if jt.shape[-2:] != (24, 3):
        raise InputDataError(f"joints must be (..., 24, 3) SMPL joints, got {tuple(jt.shape)}")
    if vt is not None and landmarks is None:
        raise InputDataError("vertices given without landmarks: pass BodyModel.landmarks")
    if fmt == KeypointFormat.SMPL24:
        return jt
    names = [_point_key(fmt, n) for n in _SET_NAMES[fmt]]
    pts = _named_points(jt, vt, landmarks or {})
    return torch.stack([pts[n] for n in names], -2)


_SKIN_OFFSETS_NP = {k: v.numpy() for k, v in _SKIN_OFFSETS.items()}


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    n = np.sqrt(np.maximum((v * v).sum(-1, keepdims=True), 1e-12))
    return v / n, n


def joint_keypoints(fmt: KeypointFormat, joints: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
    """:func:`smpl_to_keypoints` from joints alone (no vertices), in numpy float64: the same
    points by the same arithmetic (equal to rounding, tested), without torch's per-operation
    cost; stage IV makes every person-frame's points with it."""
    fmt = KeypointFormat(fmt)
    j = np.asarray(joints, dtype=np.float64)
    if j.shape[-2:] != (24, 3):
        raise InputDataError(f"joints must be (..., 24, 3) SMPL joints, got {j.shape}")
    if fmt == KeypointFormat.SMPL24:
        return j.copy()
    p = {n: j[..., i, :] for n, i in _J.items()}
    frames: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # type: ignore[type-arg]
    for name, (frame, _) in _SKIN.items():
        if frame not in frames:
            origin, (a0, a1), (b0, b1) = _FRAMES[frame]
            e1, unit = _unit(p[a1] - p[a0])
            sec = p[b1] - p[b0]
            e2, _n = _unit(sec - (sec * e1).sum(-1, keepdims=True) * e1)
            axes = np.stack([e1, e2, np.cross(e1, e2)], -1)
            frames[frame] = (p[origin], axes, unit)
        origin_p, axes, unit = frames[frame]
        p[name] = origin_p + unit * (axes @ _SKIN_OFFSETS_NP[name])
    _derived_points(p)
    return np.stack([p[_point_key(fmt, n)] for n in _SET_NAMES[fmt]], -2)


def smpl_keypoint_function(
    fmt: KeypointFormat, landmarks: Mapping[str, int] | None = None
) -> Callable[[Tensor, Tensor | None], Tensor]:
    """A closure (joints, vertices | None) -> keypoints for repeated use in an optimiser."""

    def fn(joints: Tensor, vertices: Tensor | None) -> Tensor:
        return _smpl_to_keypoints(KeypointFormat(fmt), joints, vertices, landmarks)

    return fn


# --------------------------------------------------------------------------------------------
# BlazePose-33 -> SMPL joint targets

#: SMPL joint -> BlazePose landmark(s) it is taken from directly (the mean where several).
BLAZEPOSE_TO_SMPL_DIRECT: dict[str, tuple[str, ...]] = {
    "left_hip": ("left_hip",), "right_hip": ("right_hip",),
    "left_knee": ("left_knee",), "right_knee": ("right_knee",),
    "left_ankle": ("left_ankle",), "right_ankle": ("right_ankle",),
    "left_foot": ("left_foot_index",), "right_foot": ("right_foot_index",),
    "left_shoulder": ("left_shoulder",), "right_shoulder": ("right_shoulder",),
    "left_elbow": ("left_elbow",), "right_elbow": ("right_elbow",),
    "left_wrist": ("left_wrist",), "right_wrist": ("right_wrist",),
    "left_hand": ("left_pinky", "left_index"), "right_hand": ("right_pinky", "right_index"),
    "head": ("left_ear", "right_ear"),
}  # fmt: skip


def _kabsch_batched(src: np.ndarray, dst: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
    """R (..., 3, 3) minimising sum |R src_i - dst_i|^2 for centred src, dst (..., N, 3)."""
    h = np.swapaxes(src, -1, -2) @ dst
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    diag = np.zeros((*d.shape, 3, 3))
    diag[..., 0, 0] = 1.0
    diag[..., 1, 1] = 1.0
    diag[..., 2, 2] = np.where(d == 0, 1.0, d)
    r: np.ndarray = np.swapaxes(vt, -1, -2) @ diag @ np.swapaxes(u, -1, -2)  # type: ignore[type-arg]
    return r


def smpl_targets_from_blazepose(world: np.ndarray, rest: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
    """SMPL joint targets (..., 24, 3), pelvis at the origin, from BlazePose world landmarks
    (..., 33+, 3) (metres; any frame). ``rest`` (24, 3) or (..., 24, 3): the body model's rest
    joints, for the offsets that are not landmarks.

    Approximations (BlazePose has no pelvis, spine, neck, collar or head-centre landmark):
    - hips, knees, ankles, shoulders, elbows, wrists: the landmark of that name (BlazePose's
      hip landmark sits a few cm lateral/above SMPL's hip joint centre);
    - SMPL foot (ball of the foot) = foot_index (toe tip, a few cm further forward);
    - SMPL hand (knuckles) = mean of the pinky and index knuckle landmarks;
    - pelvis / neck = hip / shoulder midpoint plus the rest skeleton's offset from that midpoint,
      rotated by the torso rotation (Kabsch fit of rest hips+shoulders to the landmarks);
    - spine1-3 = on the pelvis-neck segment at the rest skeleton's height fractions;
    - collars = neck + rotated rest offset; head = midpoint of the ears.
    Same construction as stage I's per-frame IK targets (glamr_core.perception.hmr).
    """
    w = np.asarray(world, dtype=np.float64)
    r = np.asarray(rest, dtype=np.float64)
    if w.shape[-1] != 3 or w.shape[-2] < 33 or r.shape[-2:] != (24, 3):
        raise InputDataError(
            f"world must be (..., 33, 3) BlazePose landmarks and rest (24, 3), got "
            f"{w.shape} and {r.shape}"
        )
    bp = {n: i for i, n in enumerate(BLAZEPOSE33_NAMES)}
    batch = np.broadcast_shapes(w.shape[:-2], r.shape[:-2])
    w = np.broadcast_to(w[..., :33, :], (*batch, 33, 3))
    r = np.broadcast_to(r, (*batch, 24, 3))
    t = np.zeros((*batch, 24, 3))
    for joint, srcs in BLAZEPOSE_TO_SMPL_DIRECT.items():
        t[..., _J[joint], :] = np.mean([w[..., bp[s], :] for s in srcs], axis=0)
    torso = [_J["left_hip"], _J["right_hip"], _J["left_shoulder"], _J["right_shoulder"]]
    src = r[..., torso, :] - r[..., torso, :].mean(-2, keepdims=True)
    dst = t[..., torso, :] - t[..., torso, :].mean(-2, keepdims=True)
    r0 = _kabsch_batched(src, dst)

    def rot(v: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
        out: np.ndarray = (r0 @ v[..., None])[..., 0]  # type: ignore[type-arg]
        return out

    lh, rh, ls, rs = (_J[n] for n in ("left_hip", "right_hip", "left_shoulder", "right_shoulder"))
    mid_hip_r = (r[..., lh, :] + r[..., rh, :]) / 2
    mid_sh_r = (r[..., ls, :] + r[..., rs, :]) / 2
    pelvis = (t[..., lh, :] + t[..., rh, :]) / 2 + rot(r[..., 0, :] - mid_hip_r)
    neck = (t[..., ls, :] + t[..., rs, :]) / 2 + rot(r[..., _J["neck"], :] - mid_sh_r)
    span = np.maximum(r[..., _J["neck"], 1] - r[..., 0, 1], 1e-3)
    for name in ("spine1", "spine2", "spine3"):
        f = (r[..., _J[name], 1] - r[..., 0, 1]) / span
        t[..., _J[name], :] = pelvis + f[..., None] * (neck - pelvis)
    t[..., 0, :] = pelvis
    t[..., _J["neck"], :] = neck
    for name in ("left_collar", "right_collar"):
        t[..., _J[name], :] = neck + rot(r[..., _J[name], :] - r[..., _J["neck"], :])
    res: np.ndarray = t - pelvis[..., None, :]  # type: ignore[type-arg]
    return res
