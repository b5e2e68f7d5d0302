"""Camera-frame SMPL from named 2D + 3D keypoints: swing IK, PnP root, 2D refinement, track betas.

The input is a :class:`~glamr_core.perception.seams.PersonKeypoints` (keypoints by name, any
order; BlazePose's 33 landmarks through ``landmarks.blazepose_keypoints``): the fit reads the
names in :data:`LIMB_NAMES` and :data:`~glamr_core.keypoints.BLAZEPOSE_TO_SMPL_DIRECT`, and
needs the 3D (``world``) keypoints.

Per person per frame:

1. **Targets.** The 3D world keypoints (BlazePose's: metres, hip-centred, camera-like axes) give
   targets for the SMPL joints (:func:`smpl_targets`): hips, knees, ankles, toes, shoulders,
   elbows, wrists, hands directly; the pelvis from the hips and the rest offset; the spine
   joints interpolated from pelvis to neck; the head from the ears.
2. **Betas** (per track): bone lengths measured from the targets are averaged over time
   (visibility-weighted exponential average) and the body model's shape directions are fitted
   to them (ridge-regularised Gauss-Newton on the linear joint model ``J(b) = J0 + S b``).
3. **Swing IK** (:func:`swing_ik`) onto the body model's skeleton at those betas: the root and
   spine3 rotations by Kabsch fits of their child offsets, every other joint by the minimal
   rotation that points its bone at the target, plus a twist of the hips and shoulders chosen
   so that the knee/elbow bends about its anatomical hinge axis (bone twist is otherwise not
   observable from joint positions).
4. **Root** by ``cv2.solvePnP`` of the IK skeleton's 12 limb joints against the detected 2D
   keypoints, starting from the similar-triangles depth.
5. **Refinement**: a few Gauss-Newton steps (``scipy.optimize.least_squares``) on root rotation,
   translation and the 8 limb joints' rotations (hips, knees, shoulders, elbows) against the 2D
   keypoints (confidence-weighted), with a prior pulling the limbs back to the IK solution.

The skeleton is any SMPL-format body model's joint regression (``J_regressor @ v_template``
and ``J_regressor @ shapedirs``), so the same code runs on the project's self-made model and on
the licensed SMPL files. Rotations here are numpy / OpenCV (batch 1 is far faster than torch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from glamr_core import kinematics
from glamr_core.body_model import load_smpl_arrays, resolve_model_path
from glamr_core.errors import InputDataError, ModelError
from glamr_core.keypoints import BLAZEPOSE33_NAMES, BLAZEPOSE_TO_SMPL_DIRECT
from glamr_core.perception.config import HmrConfig as HmrConfig
from glamr_core.perception.seams import PersonKeypoints
from glamr_core.types import (
    NUM_BETAS,
    SMPL_JOINT_NAMES,
    SMPL_PARENTS,
    CameraIntrinsics,
    FloatArray,
)

# SMPL joint -> the keypoint used as its 2D keypoint / direct 3D target (by name; and its
# index among BlazePose's 33 landmarks)
LIMB_JOINTS: tuple[int, ...] = (16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8)
LIMB_LANDMARKS: tuple[int, ...] = (11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)
LIMB_NAMES: tuple[str, ...] = tuple(BLAZEPOSE33_NAMES[i] for i in LIMB_LANDMARKS)
# joints whose rotations the 2D refinement adjusts
REFINE_JOINTS: tuple[int, ...] = (1, 2, 4, 5, 16, 17, 18, 19)
# (joint, child, grandchild, hinge axis of the child in its own rest frame)
HINGES: tuple[tuple[int, int, int, tuple[float, float, float]], ...] = (
    (1, 4, 7, (1.0, 0.0, 0.0)),
    (2, 5, 8, (1.0, 0.0, 0.0)),
    (16, 18, 20, (0.0, -1.0, 0.0)),
    (17, 19, 21, (0.0, 1.0, 0.0)),
)
# bones used to fit betas: (joint a, joint b)
SHAPE_BONES: tuple[tuple[int, int], ...] = (
    (1, 4), (4, 7), (2, 5), (5, 8), (16, 18), (18, 20), (17, 19), (19, 21), (1, 2), (16, 17),
    (0, 12),
)  # fmt: skip


@dataclass(frozen=True)
class JointModel:
    """The body model's joints as a linear function of betas (SMPL's joint regression).

    Attributes:
        template: (24, 3) rest joints at zero betas (SMPL rest frame: y up, x the body's left,
            z forward), metres.
        shapedirs: (24, 3, B) joint shape directions.
    """

    template: FloatArray
    shapedirs: FloatArray

    def rest_joints(self, betas: FloatArray) -> FloatArray:
        """(24, 3) rest joints for betas (B',) (extra entries ignored, missing ones zero)."""
        b = np.zeros(self.shapedirs.shape[2])
        n = min(len(b), len(betas))
        b[:n] = betas[:n]
        return np.asarray(self.template + self.shapedirs @ b, dtype=np.float64)

    @staticmethod
    def from_smpl_arrays(
        v_template: FloatArray, shapedirs: FloatArray, j_regressor: FloatArray
    ) -> JointModel:
        """From SMPL-format arrays: v_template (V, 3), shapedirs (V, 3, B), J_regressor (24, V)."""
        jr = np.asarray(j_regressor, dtype=np.float64)
        if jr.shape[0] != 24 or v_template.shape != (jr.shape[1], 3):
            raise ModelError(
                f"not an SMPL-format model: J_regressor {jr.shape}, v {v_template.shape}"
            )
        return JointModel(jr @ v_template, np.einsum("jv,vcb->jcb", jr, shapedirs))


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """a x b for two 3-vectors (np.cross costs ~10 us of axis handling per call)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _rodrigues(v: FloatArray) -> FloatArray:
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-12:
        return np.eye(3)
    x, y, z = x / th, y / th, z / th
    s, c = math.sin(th), math.cos(th)
    t = 1.0 - c
    return np.array(
        [[c + t * x * x, t * x * y - s * z, t * x * z + s * y],
         [t * x * y + s * z, c + t * y * y, t * y * z - s * x],
         [t * x * z - s * y, t * y * z + s * x, c + t * z * z]]
    )  # fmt: skip


def _log(r: FloatArray) -> FloatArray:
    v, _ = cv2.Rodrigues(np.asarray(r, dtype=np.float64))
    return np.asarray(v.reshape(3), dtype=np.float64)


def _swing(a: FloatArray, b: FloatArray) -> FloatArray:
    """Minimal rotation taking direction a (3,) to direction b (3,)."""
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    bx, by, bz = float(b[0]), float(b[1]), float(b[2])
    na = max(math.sqrt(ax * ax + ay * ay + az * az), 1e-12)
    nb = max(math.sqrt(bx * bx + by * by + bz * bz), 1e-12)
    ax, ay, az, bx, by, bz = ax / na, ay / na, az / na, bx / nb, by / nb, bz / nb
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    s, c = math.sqrt(cx * cx + cy * cy + cz * cz), ax * bx + ay * by + az * bz
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        a = np.array([ax, ay, az])
        perp = _cross(a, np.array([1.0, 0.0, 0.0] if abs(ax) < 0.9 else [0.0, 1.0, 0.0]))
        return _rodrigues(perp / np.linalg.norm(perp) * np.pi)
    th = math.atan2(s, c) / s
    return _rodrigues(np.array([cx * th, cy * th, cz * th]))


def kabsch(src: FloatArray, dst: FloatArray, w: FloatArray | None = None) -> FloatArray:
    """Rotation R (3, 3) minimising sum w |R src_i - dst_i|^2; src, dst (N, 3) (not centred)."""
    ww = np.ones(len(src)) if w is None else w
    h = (src * ww[:, None]).T @ dst
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return np.asarray(vt.T @ np.diag([1.0, 1.0, d]) @ u.T)


def forward_kinematics(local: FloatArray, rest: FloatArray) -> tuple[FloatArray, FloatArray]:
    """local (24, 3, 3) rotations, rest (24, 3) joints -> global rotations (24, 3, 3) and
    joints (24, 3) with the pelvis at the origin.

    The project's one SMPL-24 chain (glamr_core.kinematics, batched over the tree's depth
    levels) with the pelvis at the origin.
    """
    pose = kinematics.forward_kinematics(rest, local, root_position=np.zeros(3))
    return pose.rotations, pose.joints


def smpl_targets(world: FloatArray, rest: FloatArray) -> FloatArray:
    """SMPL joint targets (24, 3), pelvis at the origin, from BlazePose world landmarks (33+, 3);
    the construction of :func:`glamr_core.keypoints.smpl_targets_from_blazepose` (rest (24, 3)
    supplies the offsets that are not landmarks) written out for one person: the same values
    (a test compares them) at about a fifth of the cost of the general, batched function."""
    return _smpl_targets(world, rest, _DIRECT_A, _DIRECT_B)


def _smpl_targets(
    world: FloatArray, rest: FloatArray, ia: npt.NDArray[np.intp], ib: npt.NDArray[np.intp]
) -> FloatArray:
    """:func:`smpl_targets` with the direct targets' keypoints at rows ``ia`` / ``ib`` of
    ``world`` (the rows of :data:`_DIRECT_A` / :data:`_DIRECT_B`'s names)."""
    w = np.asarray(world, dtype=np.float64)
    r = np.asarray(rest, dtype=np.float64)
    t = np.zeros((24, 3))
    t[_DIRECT_J] = (w[ia] + w[ib]) / 2
    src = r[_TORSO] - r[_TORSO].mean(0)
    dst = t[_TORSO] - t[_TORSO].mean(0)
    u, _, vt = np.linalg.svd(src.T @ dst)
    d = float(np.sign(np.linalg.det(vt.T @ u.T)))
    r0 = vt.T @ np.diag([1.0, 1.0, 1.0 if d == 0 else d]) @ u.T
    mid_hip_r = (r[1] + r[2]) / 2
    mid_sh_r = (r[16] + r[17]) / 2
    pelvis = (t[1] + t[2]) / 2 + r0 @ (r[0] - mid_hip_r)
    neck = (t[16] + t[17]) / 2 + r0 @ (r[12] - mid_sh_r)
    span = max(float(r[12, 1] - r[0, 1]), 1e-3)
    f = (r[[3, 6, 9], 1] - r[0, 1]) / span
    t[[3, 6, 9]] = pelvis + f[:, None] * (neck - pelvis)
    t[0] = pelvis
    t[12] = neck
    t[[13, 14]] = neck + (r[[13, 14]] - r[12]) @ r0.T
    return np.asarray(t - pelvis, dtype=np.float64)


def swing_ik(targets: FloatArray, rest: FloatArray) -> FloatArray:
    """Local rotations (24, 3, 3) that point the skeleton ``rest`` (24, 3) at ``targets``
    (24, 3, pelvis-relative). See the module docstring."""
    return _swing_ik(targets, rest)[0]


def _swing_ik(targets: FloatArray, rest: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`swing_ik`'s local rotations (24, 3, 3) and the global rotations (24, 3, 3) and
    posed joints (24, 3, pelvis at the origin) it built them with (= ``forward_kinematics``
    of the local rotations)."""
    children = _CHILDREN
    off = rest - rest[_PARENT0]
    g = np.zeros((24, 3, 3))
    p = np.zeros((24, 3))
    idx = [1, 2, 3]  # the root's children (targets are pelvis-relative)
    g[0] = kabsch(rest[idx] - rest[0], targets[idx])
    hinge = _HINGE_OF
    for j in range(1, 24):
        q = SMPL_PARENTS[j]
        p[j] = p[q] + g[q] @ off[j]
        if j == 9:
            kids = [12, 16, 17]
            g[j] = kabsch(rest[kids] - rest[j], targets[kids] - p[j])
        elif j in (13, 14) or not children[j]:
            g[j] = g[q]
        else:
            c = children[j][0]
            g[j] = _swing(g[q] @ off[c], targets[c] - p[j]) @ g[q]
            if j in hinge:
                g[j] = _hinge_twist(g[j], p[j], rest, targets, hinge[j])
    local = np.empty_like(g)
    local[0] = g[0]
    local[1:] = g[_PARENT0[1:]].transpose(0, 2, 1) @ g[1:]
    return local, g, p


def _hinge_twist(
    gj: FloatArray,
    pj: FloatArray,
    rest: FloatArray,
    targets: FloatArray,
    h: tuple[int, int, int, tuple[float, float, float]],
) -> FloatArray:
    """Twist gj about its bone so that the child's bend axis lines up with the hinge axis."""
    j, c, gc, axis = h
    b = rest[c] - rest[j]
    b = b / max(float(np.linalg.norm(b)), 1e-12)
    pc = pj + gj @ (rest[c] - rest[j])
    d = gj.T @ (targets[gc] - pc)
    r = rest[gc] - rest[c]
    cosang = float(np.dot(r, d) / max(float(np.linalg.norm(r) * np.linalg.norm(d)), 1e-12))
    if cosang > np.cos(np.deg2rad(15.0)):
        return gj  # nearly straight: the hinge tells nothing
    # Twisting gj by psi about b turns d (child frame) into d(psi) = R(b, -psi) d. A hinge
    # rotation about h keeps h . d = h . r, and must bend the right way (h . (r x d) > 0).
    hv = np.asarray(axis)
    d = d * (np.linalg.norm(r) / max(float(np.linalg.norm(d)), 1e-12))
    bd = float(b @ d)
    bxd = _cross(b, d)

    def d_of(psi: float) -> FloatArray:
        return np.asarray(d * np.cos(psi) - bxd * np.sin(psi) + b * bd * (1 - np.cos(psi)))

    a1, b1, c1 = float(hv @ (d - b * bd)), float(hv @ -bxd), float(hv @ b) * bd - float(hv @ r)
    amp = float(np.hypot(a1, b1))
    base = float(np.arctan2(b1, a1))
    if amp > 1e-9 and abs(c1) <= amp:
        off = float(np.arccos(-c1 / amp))
        cands = [base + off, base - off]
    else:  # no exact hinge solution: bend as much as possible about h
        a2 = float(hv @ _cross(r, d - b * bd))
        b2 = float(hv @ _cross(r, -bxd))
        cands = [float(np.arctan2(b2, a2))]
    best = max(cands, key=lambda psi: float(hv @ _cross(r, d_of(psi))))
    return np.asarray(gj @ _rodrigues(b * best))


@dataclass
class HmrResult:
    """Camera-frame SMPL for one person in one frame.

    Attributes:
        body_pose: (23, 3) axis-angle.
        root_orient: (3,) axis-angle, camera frame.
        root_position: (3,) pelvis, camera frame, metres.
        betas: (NUM_BETAS,).
        joints: (24, 3) camera frame, metres.
        reprojection_px: median 2D distance of the 12 limb joints to their keypoints.
    """

    body_pose: FloatArray
    root_orient: FloatArray
    root_position: FloatArray
    betas: FloatArray
    joints: FloatArray
    reprojection_px: float


@dataclass
class _ShapeState:
    lengths: FloatArray = field(default_factory=lambda: np.zeros(len(SHAPE_BONES)))
    weights: FloatArray = field(default_factory=lambda: np.zeros(len(SHAPE_BONES)))
    betas: FloatArray = field(default_factory=lambda: np.zeros(NUM_BETAS))


def default_joint_model(path: Path | None) -> JointModel:
    """The body model's joints: ``path``, else $GLAMR_SMPL_MODEL, else the project's default
    self-made model (glamr_core.body_model); .npz or official SMPL .pkl."""
    arrays = load_smpl_arrays(resolve_model_path(path))
    jr = arrays["J_regressor"]
    return JointModel.from_smpl_arrays(
        np.asarray(arrays["v_template"], np.float64),
        np.asarray(arrays["shapedirs"], np.float64),
        np.asarray(jr.todense() if hasattr(jr, "todense") else jr, np.float64),
    )


def project(points: FloatArray, k: CameraIntrinsics) -> FloatArray:
    """(N, 3) camera-frame points -> (N, 2) pixels."""
    z = np.maximum(points[:, 2], 1e-6)
    return np.stack([k.fx * points[:, 0] / z + k.cx, k.fy * points[:, 1] / z + k.cy], axis=1)


class CameraFrameHmr:
    """Named keypoints -> camera-frame SMPL, with per-track shape state."""

    def __init__(
        self, config: HmrConfig | None = None, joint_model: JointModel | None = None
    ) -> None:
        self.config = HmrConfig() if config is None else config
        self.model = (
            default_joint_model(self.config.body_model_path) if joint_model is None else joint_model
        )
        self._shape: dict[str, _ShapeState] = {}

    def forget(self, track_id: str) -> None:
        self._shape.pop(track_id, None)

    def update_betas(self, track_id: str, targets: FloatArray, conf: FloatArray) -> FloatArray:
        """Fold this frame's bone lengths (targets (24, 3), per-joint confidence (24,)) into the
        track's average and refit betas (NUM_BETAS,)."""
        c = self.config
        st = self._shape.setdefault(track_id, _ShapeState())
        lengths = np.linalg.norm(targets[_BONE_A] - targets[_BONE_B], axis=1)
        w = np.minimum(conf[_BONE_A], conf[_BONE_B])
        m = np.where(st.weights > 0, c.shape_momentum, 0.0) * np.ones(len(w))
        st.lengths = np.where(
            w > 0,
            (m * st.weights * st.lengths + (1 - m) * w * lengths)
            / np.maximum(m * st.weights + (1 - m) * w, 1e-9),
            st.lengths,
        )
        st.weights = np.maximum(m * st.weights + (1 - m) * w, st.weights * m)
        nb = self.model.shapedirs.shape[2]
        beta = st.betas[:nb].copy()
        s = self.model.shapedirs
        used = st.weights > 0
        if not used.any():
            return st.betas.copy()
        ia, ib = _BONE_A[used], _BONE_B[used]
        ds = s[ia] - s[ib]  # (K, 3, nb)
        wk = np.sqrt(st.weights[used]) / np.maximum(st.lengths[used], 1e-3)  # relative residuals
        for _ in range(6):
            rest = self.model.rest_joints(beta)
            v = rest[ia] - rest[ib]
            n = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
            a_mat = wk[:, None] * np.einsum("kc,kcb->kb", v / n[:, None], ds)
            r_vec = wk * (st.lengths[used] - n)
            step = np.linalg.solve(
                a_mat.T @ a_mat + c.shape_ridge * np.eye(nb), a_mat.T @ r_vec - c.shape_ridge * beta
            )
            beta = np.clip(beta + step, -3.0, 3.0)
            if float(np.abs(step).max()) < 1e-9:
                break  # converged (the track's previous betas are the start)
        st.betas[:nb] = beta
        return st.betas.copy()

    def fit(self, track_id: str, person: PersonKeypoints, k: CameraIntrinsics) -> HmrResult:
        """Camera-frame SMPL for one person's keypoints in one frame (InputDataError when
        they have no 3D keypoints or lack a name the fit reads)."""
        c = self.config
        if person.world is None:
            raise InputDataError(
                "the camera-frame SMPL fit needs 3D keypoints (PersonKeypoints.world); this "
                "keypoint model gives none"
            )
        world = person.world
        ia, ib = person.index(_DIRECT_A_NAMES), person.index(_DIRECT_B_NAMES)
        li = person.index(LIMB_NAMES)
        hips, shoulders = person.index(_HIP_NAMES), person.index(_SHOULDER_NAMES)
        base_rest = self.model.rest_joints(np.zeros(NUM_BETAS))
        targets = _smpl_targets(world, base_rest, ia, ib)
        conf_lm = person.confidence
        conf = np.ones(24)
        for j, i in zip(LIMB_JOINTS, li, strict=True):
            conf[j] = conf_lm[i]
        conf[0] = min(conf_lm[hips[0]], conf_lm[hips[1]])
        conf[12] = min(conf_lm[shoulders[0]], conf_lm[shoulders[1]])
        betas = self.update_betas(track_id, targets, conf)
        rest = self.model.rest_joints(betas)
        targets = _smpl_targets(world, rest, ia, ib)
        local, g_ik, joints = _swing_ik(targets, rest)

        kp = person.uv[li]
        kc = conf_lm[li]
        use = kc >= c.min_keypoint_confidence
        if use.sum() < 6:
            use = np.zeros(len(kc), bool)
            use[np.argsort(-kc)[:6]] = True
        obj = joints[list(LIMB_JOINTS)]
        kmat = k.matrix()
        h3 = float(np.ptp(obj[use], axis=0).max())
        h2 = float(np.ptp(kp[use], axis=0).max())
        z0 = k.fx * h3 / max(h2, 1.0)
        ctr = kp[use].mean(0)
        t0 = np.array([(ctr[0] - k.cx) * z0 / k.fx, (ctr[1] - k.cy) * z0 / k.fy, z0]) - obj[
            use
        ].mean(0)
        ok, rvec, tvec = cv2.solvePnP(
            obj[use].astype(np.float64), kp[use].astype(np.float64), kmat, None,
            rvec=np.zeros((3, 1)), tvec=t0.reshape(3, 1), useExtrinsicGuess=True,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )  # fmt: skip
        rv = np.asarray(rvec, dtype=np.float64).reshape(3)
        tv = np.asarray(tvec, dtype=np.float64).reshape(3)
        r_cam = _rodrigues(rv) if ok else np.eye(3)
        t_cam = tv if ok and tv[2] > 0.1 else t0
        # fold the PnP rotation into the root
        local[0] = r_cam @ local[0]
        if c.refine_iterations > 0:
            local, t_cam = self._refine(
                local, rest, t_cam, kp, np.where(use, kc, 0.0), k, g_ik, joints
            )
        g, joints = forward_kinematics(local, rest)
        joints_cam = joints + t_cam
        err = np.linalg.norm(project(joints_cam[list(LIMB_JOINTS)], k) - kp, axis=1)
        body_pose = _log_many(local[1:])
        return HmrResult(
            body_pose=body_pose, root_orient=_log(g[0]), root_position=joints_cam[0].copy(),
            betas=betas, joints=joints_cam, reprojection_px=float(np.median(err[use])),
        )  # fmt: skip

    def _refine(
        self,
        local: FloatArray,
        rest: FloatArray,
        t: FloatArray,
        kp: FloatArray,
        w: FloatArray,
        k: CameraIntrinsics,
        g_ik: FloatArray,
        p_ik: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Damped Gauss-Newton with the analytic Jacobian of the projected limb joints.

        Parameters: root rotation (left increment, camera frame), translation, and right
        increments of the REFINE_JOINTS local rotations; prior on the limb increments.
        The refined joints move only the four limb chains (hip-knee-ankle, shoulder-elbow-
        wrist), so each iteration poses just those (batched over the chains) on the torso,
        which stays fixed relative to the root. ``g_ik`` (24, 3, 3), ``p_ik`` (24, 3): the IK's
        global rotations and joints (the pose before the PnP rotation was folded into
        ``local[0]``), which give the torso in the root's frame.
        """
        c = self.config
        loc = local.copy()
        tt = t.copy()
        n_l = len(LIMB_JOINTS)
        n_p = 6 + 3 * len(REFINE_JOINTS)
        acc = np.zeros(n_p)
        sw = np.sqrt(w)
        prior2 = c.refine_prior**2
        # chain parents' rotations and chain starts' positions in the root's frame
        par_rel = g_ik[0].T @ g_ik[_CHAIN_PARENT]  # (4, 3, 3)
        start_rel = p_ik[_CHAIN_START] @ g_ik[0]  # (4, 3) = root^T p per row
        off_m = (rest[_CHAIN_MID] - rest[_CHAIN_START])[:, :, None]
        off_e = (rest[_CHAIN_END] - rest[_CHAIN_MID])[:, :, None]
        eye_p = np.eye(3)
        dp = np.zeros((n_l, 3, n_p))
        dp[:, :, 3:6] = eye_p
        dproj = np.zeros((n_l, 2, 3))
        lam = 1e-2
        for _ in range(c.refine_iterations):
            g0 = loc[0]
            gs = g0 @ par_rel @ loc[_CHAIN_START]  # (4, 3, 3)
            ps = start_rel @ g0.T
            pm = ps + (gs @ off_m)[:, :, 0]
            gm = gs @ loc[_CHAIN_MID]
            pe = pm + (gm @ off_e)[:, :, 0]
            chain_p = np.concatenate([ps, pm, pe])  # (12, 3): starts, mids, ends
            limb_p = chain_p[_LIMB_FROM_CHAIN]  # (L, 3) in LIMB_JOINTS order
            ref_p = chain_p[_REFINE_FROM_CHAIN]  # (M, 3) in REFINE_JOINTS order
            ref_g = np.concatenate([gs, gm])[_REFINE_FROM_CHAIN]  # (M, 3, 3)
            pc = limb_p + tt
            z = np.maximum(pc[:, 2], 1e-6)
            uv = np.stack([k.fx * pc[:, 0] / z + k.cx, k.fy * pc[:, 1] / z + k.cy], axis=1)
            r = ((uv - kp) * sw[:, None]).reshape(-1)
            # d(projection)/d(point) (L, 2, 3), weighted
            dproj[:, 0, 0] = k.fx / z
            dproj[:, 0, 2] = -k.fx * pc[:, 0] / z**2
            dproj[:, 1, 1] = k.fy / z
            dproj[:, 1, 2] = -k.fy * pc[:, 1] / z**2
            dproj_w = dproj * sw[:, None, None]
            # d(point)/d(params) (L, 3, P): root rotation, translation, refined joints
            dp[:, :, 0:3] = -_skew_many(limb_p)
            rel = limb_p[:, None, :] - ref_p[None, :, :]  # (L, M, 3)
            blocks = -_skew_many(rel.reshape(-1, 3)).reshape(n_l, -1, 3, 3)
            blocks = blocks @ ref_g[None]  # (L, M, 3, 3)
            blocks *= _REFINE_ANCESTOR[:, :, None, None]
            dp[:, :, 6:] = blocks.transpose(0, 2, 1, 3).reshape(n_l, 3, -1)
            jac = (dproj_w @ dp).reshape(2 * n_l, n_p)
            # normal equations of [jac; prior rows on the limb increments]
            hmat = jac.T @ jac
            hmat[_PRIOR_DIAG, _PRIOR_DIAG] += prior2
            grad = jac.T @ r
            grad[6:] += prior2 * acc[6:]
            step = np.asarray(
                -np.linalg.solve(hmat + lam * np.diag(np.diag(hmat) + 1e-6), grad), np.float64
            )
            acc += step
            loc[0] = _rodrigues(step[0:3]) @ loc[0]
            tt = tt + step[3:6]
            loc[_REFINE_IDX] = loc[_REFINE_IDX] @ _rodrigues_many(step[6:].reshape(-1, 3))
        return loc, tt


def _rodrigues_many(v: FloatArray) -> FloatArray:
    """Rotation matrices (N, 3, 3) of axis-angle vectors v (N, 3)."""
    th = np.sqrt((v * v).sum(1))
    ax = v / np.maximum(th, 1e-300)[:, None]
    kk = _skew_many(ax)
    s, c1 = np.sin(th)[:, None, None], (1.0 - np.cos(th))[:, None, None]
    out = np.eye(3) + s * kk + c1 * (kk @ kk)
    out[th < 1e-12] = np.eye(3)
    return np.asarray(out)


def _log_many(r: FloatArray) -> FloatArray:
    """Axis-angle vectors (N, 3) of rotation matrices r (N, 3, 3) (as cv2.Rodrigues; angles
    within 1e-3 rad of pi go through it, the rest in closed form)."""
    v = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], 1)
    s = 0.5 * np.sqrt((v * v).sum(1))
    c = 0.5 * (r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2] - 1.0)
    th = np.arctan2(s, c)
    out = v * np.where(s > 1e-12, th / (2.0 * np.maximum(s, 1e-300)), 0.5)[:, None]
    for i in np.flatnonzero(th > np.pi - 1e-3):
        out[i] = _log(r[i])
    return np.asarray(out)


def _skew_many(v: FloatArray) -> FloatArray:
    """Skew matrices (N, 3, 3) of vectors v (N, 3)."""
    out = np.zeros((len(v), 3, 3))
    out[:, 0, 1], out[:, 0, 2], out[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    out[:, 1, 0], out[:, 2, 0], out[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    return out


def _is_ancestor(a: int, j: int) -> bool:
    """True if joint a is j or one of its ancestors."""
    while j >= 0:
        if j == a:
            return True
        j = SMPL_PARENTS[j]
    return False


# (limb joint, refined joint): 1 where the refined joint moves the limb joint
_REFINE_ANCESTOR = np.array(
    [[float(_is_ancestor(jr, jn)) for jr in REFINE_JOINTS] for jn in LIMB_JOINTS]
)
_BONE_A = np.array([a for a, _ in SHAPE_BONES])
_BONE_B = np.array([b for _, b in SHAPE_BONES])
# parent of each joint, the root its own (forward_kinematics' offsets; row 0 unused)
_PARENT0 = np.array([max(q, 0) for q in SMPL_PARENTS])


_CHILDREN: dict[int, list[int]] = {j: [] for j in range(24)}
for _j in range(1, 24):
    _CHILDREN[SMPL_PARENTS[_j]].append(_j)
_HINGE_OF = {h[0]: h for h in HINGES}
_SMPL_INDEX = {n: i for i, n in enumerate(SMPL_JOINT_NAMES)}
_BP_INDEX = {n: i for i, n in enumerate(BLAZEPOSE33_NAMES)}
# direct targets: SMPL joint <- mean of BlazePose landmarks a and b (a == b for one landmark)
_DIRECT_J = np.array([_SMPL_INDEX[j] for j in BLAZEPOSE_TO_SMPL_DIRECT])
_DIRECT_A = np.array([_BP_INDEX[s[0]] for s in BLAZEPOSE_TO_SMPL_DIRECT.values()])
_DIRECT_B = np.array([_BP_INDEX[s[-1]] for s in BLAZEPOSE_TO_SMPL_DIRECT.values()])
_DIRECT_A_NAMES = tuple(s[0] for s in BLAZEPOSE_TO_SMPL_DIRECT.values())
_DIRECT_B_NAMES = tuple(s[-1] for s in BLAZEPOSE_TO_SMPL_DIRECT.values())
_HIP_NAMES = ("left_hip", "right_hip")
_SHOULDER_NAMES = ("left_shoulder", "right_shoulder")
_TORSO = np.array([1, 2, 16, 17])  # hips and shoulders: the torso rotation's Kabsch fit
# the refinement's limb chains: parents, starts (hips, shoulders), mids, ends
_CHAIN_PARENT = np.array([0, 0, 13, 14])
_CHAIN_START = np.array([1, 2, 16, 17])
_CHAIN_MID = np.array([4, 5, 18, 19])
_CHAIN_END = np.array([7, 8, 20, 21])
_CHAIN_ORDER = [*_CHAIN_START.tolist(), *_CHAIN_MID.tolist(), *_CHAIN_END.tolist()]
_LIMB_FROM_CHAIN = np.array([_CHAIN_ORDER.index(j) for j in LIMB_JOINTS])
_REFINE_FROM_CHAIN = np.array([_CHAIN_ORDER.index(j) for j in REFINE_JOINTS])
_REFINE_IDX = np.array(REFINE_JOINTS)
_PRIOR_DIAG = np.arange(6, 6 + 3 * len(REFINE_JOINTS))
