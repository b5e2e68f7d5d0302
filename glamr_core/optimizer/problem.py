"""Stage IV inputs and state as arrays: one person's series, the dense window the energy sees.

A person's body enters stage IV only as rigid point sets in the root frame: the 2D keypoints'
3D points and the penetration spheres, both computed once from the (infilled) body pose by
forward kinematics with zero root rotation / translation, relative to the pelvis. The variables
are each person's root pose per frame (R, p) in the world and the camera pose T_world_cam per
frame; the egocentric trajectory psi is a function of consecutive root poses
(glamr_core.geometry.global_to_ego), so E_reg is evaluated on psi exactly while the solver works
in root-pose coordinates, where every residual touches at most three frames (a banded system).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from glamr_core.errors import InputDataError
from glamr_core.optimizer.evidence import FrameEvidence

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: SMPL joints carrying a penetration sphere, and their radii in metres. A documented coarse
#: body approximation (torso chain, head, hips, shoulders, knees, ankles, elbows, wrists),
#: radii from typical adult limb half-widths; it only has to stop two bodies overlapping.
SPHERE_JOINTS: tuple[int, ...] = (0, 1, 2, 3, 6, 9, 12, 15, 16, 17, 4, 5, 7, 8, 18, 19, 20, 21)
SPHERE_RADII: tuple[float, ...] = (
    0.13, 0.09, 0.09, 0.12, 0.12, 0.12, 0.07, 0.10, 0.07, 0.07,
    0.07, 0.07, 0.05, 0.05, 0.05, 0.05, 0.04, 0.04,
)  # fmt: skip


@dataclass
class PersonSeries:
    """Stage IV input for one person over the contiguous frames ``start .. start + n - 1``.

    Attributes:
        track_id: stable id.
        start: global frame index of the person's first frame.
        points_local: (n, K, 3) 3D points of the K 2D keypoints in the root frame, pelvis at 0.
        kp2d: (n, K, 2) observed keypoints, pixels.
        kp_conf: (n, K) their confidences (ignored where ``visible`` is False).
        visible: (n,) observed by stage I in that frame.
        cam_rot: (n, 3, 3) stage I root orientation in the camera frame.
        cam_pos: (n, 3) stage I pelvis position in the camera frame, metres.
        ego: (n, 11) stage III egocentric trajectory psi; ``ego[0]`` holds the absolute start in
            the person's own trajectory frame (only its z and eta are used).
        spheres_local: (n, S, 3) penetration sphere centres in the root frame (SPHERE_JOINTS).
    """

    track_id: str
    start: int
    points_local: FloatArray
    kp2d: FloatArray
    kp_conf: FloatArray
    visible: BoolArray
    cam_rot: FloatArray
    cam_pos: FloatArray
    ego: FloatArray
    spheres_local: FloatArray

    @property
    def n(self) -> int:
        return int(self.ego.shape[0])

    def validate(self) -> None:
        n, k = self.n, self.points_local.shape[1] if self.points_local.ndim == 3 else -1
        want = {
            "points_local": (n, k, 3), "kp2d": (n, k, 2), "kp_conf": (n, k), "visible": (n,),
            "cam_rot": (n, 3, 3), "cam_pos": (n, 3), "ego": (n, 11),
            "spheres_local": (n, len(SPHERE_JOINTS), 3),
        }  # fmt: skip
        for name, shape in want.items():
            got = tuple(np.shape(getattr(self, name)))
            if got != shape:
                raise InputDataError(
                    f"PersonSeries {self.track_id!r}: {name} must be {shape}, got {got}"
                )
        for name in ("points_local", "cam_rot", "cam_pos", "ego", "spheres_local"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise InputDataError(f"PersonSeries {self.track_id!r}: {name} has NaN/inf")


@dataclass
class Window:
    """The dense (P people x Tw frames) arrays the energy is evaluated on (torch float64).

    Frames ``0 .. n_fixed - 1`` are frozen (anchors); frames ``n_fixed .. Tw - 1`` are free.
    Absent (person, frame) entries hold arbitrary finite values and are masked.

    Attributes:
        intr: (4,) fx, fy, cx, cy.
        cam_R: (Tw, 3, 3) R_world_cam; cam_t: (Tw, 3) camera centre in the world.
        root_R: (P, Tw, 3, 3) world root rotation; root_p: (P, Tw, 3) world pelvis.
        present, visible, is_start: (P, Tw) bool masks.
        pts: (P, Tw, K, 3); kp: (P, Tw, K, 2); conf: (P, Tw, K) (already thresholded).
        hmr_R: (P, Tw, 3, 3); hmr_p: (P, Tw, 3) stage I camera-frame root.
        ego: (P, Tw, 11) stage III psi.
        prior_R, prior_p: (P, Tw, 3, 3), (P, Tw, 3) stage III's global trajectory aligned into
            the world at the person's start (the "global" ablation and the gauge use it).
        spheres: (P, Tw, S, 3) local sphere centres; radii: (S,).
        gauge: (P,) bool, whose start xy / heading is held at prior_p / prior_R.
        n_fixed: number of frozen leading frames.
        anchored: (Tw,) bool, frames already committed (causal): their camera and roots are
            pulled towards anchor_cam_R / anchor_cam_t / anchor_root_R / anchor_root_p (the
            committed values) by the anchor prior.
        camera_evidence: per window frame, the camera evidence items
            (glamr_core.optimizer.evidence); items relating a frame to the previous one are
            ignored at t = 0. Each kind's energy term: glamr_core.optimizer.energy.EVIDENCE_TERMS.
    """

    intr: Tensor
    cam_R: Tensor
    cam_t: Tensor
    root_R: Tensor
    root_p: Tensor
    present: Tensor
    visible: Tensor
    is_start: Tensor
    pts: Tensor
    kp: Tensor
    conf: Tensor
    hmr_R: Tensor
    hmr_p: Tensor
    ego: Tensor
    prior_R: Tensor
    prior_p: Tensor
    spheres: Tensor
    radii: Tensor
    gauge: Tensor
    n_fixed: int
    anchored: Tensor
    anchor_cam_R: Tensor
    anchor_cam_t: Tensor
    anchor_root_R: Tensor
    anchor_root_p: Tensor
    camera_evidence: list[FrameEvidence] = field(default_factory=list)
    reg_scale: Tensor | None = None
    """(P, Tw) multiplier of E_reg's planar step (dx, dy, heading change) into each frame
    (None: 1 everywhere); height and tilt keep their weight."""

    @property
    def num_frames(self) -> int:
        return int(self.cam_R.shape[0])

    @property
    def num_people(self) -> int:
        return int(self.root_R.shape[0])


def empty_window(num_people: int, num_frames: int, num_kp: int) -> Window:
    """A window of the given size filled with identity poses and all-absent masks."""
    P, T, K, S = num_people, num_frames, num_kp, len(SPHERE_JOINTS)
    dt = torch.float64
    eye = torch.eye(3, dtype=dt)
    return Window(
        intr=torch.zeros(4, dtype=dt),
        cam_R=eye.repeat(T, 1, 1),
        cam_t=torch.zeros(T, 3, dtype=dt),
        root_R=eye.repeat(P, T, 1, 1),
        root_p=torch.zeros(P, T, 3, dtype=dt),
        present=torch.zeros(P, T, dtype=torch.bool),
        visible=torch.zeros(P, T, dtype=torch.bool),
        is_start=torch.zeros(P, T, dtype=torch.bool),
        pts=torch.zeros(P, T, K, 3, dtype=dt),
        kp=torch.zeros(P, T, K, 2, dtype=dt),
        conf=torch.zeros(P, T, K, dtype=dt),
        hmr_R=eye.repeat(P, T, 1, 1),
        hmr_p=torch.zeros(P, T, 3, dtype=dt),
        ego=torch.zeros(P, T, 11, dtype=dt),
        prior_R=eye.repeat(P, T, 1, 1),
        prior_p=torch.zeros(P, T, 3, dtype=dt),
        spheres=torch.zeros(P, T, S, 3, dtype=dt),
        radii=torch.tensor(SPHERE_RADII, dtype=dt),
        gauge=torch.zeros(P, dtype=torch.bool),
        n_fixed=0,
        anchored=torch.zeros(T, dtype=torch.bool),
        anchor_cam_R=eye.repeat(T, 1, 1),
        anchor_cam_t=torch.zeros(T, 3, dtype=dt),
        anchor_root_R=eye.repeat(P, T, 1, 1),
        anchor_root_p=torch.zeros(P, T, 3, dtype=dt),
        camera_evidence=[() for _ in range(T)],
    )
