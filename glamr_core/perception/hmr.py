"""Camera-frame SMPL from BlazePose landmarks: swing IK, PnP root, 2D refinement, track betas.

Per person per frame:

1. **Targets.** BlazePose's 3D world landmarks (metres, hip-centred, camera-like axes) give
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

from glamr_core.body_model import load_smpl_arrays, resolve_model_path
from glamr_core.errors import InputDataError, ModelError
from glamr_core.keypoints import smpl_targets_from_blazepose
from glamr_core.perception.landmarks import PoseLandmarks
from glamr_core.types import NUM_BETAS, SMPL_PARENTS, CameraIntrinsics, FloatArray

# SMPL joint -> BlazePose landmark used as its 2D keypoint / direct 3D target.
LIMB_JOINTS: tuple[int, ...] = (16, 17, 18, 19, 20, 21, 1, 2, 4, 5, 7, 8)
LIMB_LANDMARKS: tuple[int, ...] = (11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)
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
    a = a / max(float(np.linalg.norm(a)), 1e-12)
    b = b / max(float(np.linalg.norm(b)), 1e-12)
    axis = _cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.dot(a, b))
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        perp = _cross(a, np.array([1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0]))
        return _rodrigues(perp / np.linalg.norm(perp) * np.pi)
    return _rodrigues(axis / s * np.arctan2(s, c))


def kabsch(src: FloatArray, dst: FloatArray, w: FloatArray | None = None) -> FloatArray:
    """Rotation R (3, 3) minimising sum w |R src_i - dst_i|^2; src, dst (N, 3) (not centred)."""
    ww = np.ones(len(src)) if w is None else w
    h = (src * ww[:, None]).T @ dst
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    return np.asarray(vt.T @ np.diag([1.0, 1.0, d]) @ u.T)


def forward_kinematics(local: FloatArray, rest: FloatArray) -> tuple[FloatArray, FloatArray]:
    """local (24, 3, 3) rotations, rest (24, 3) joints -> global rotations (24, 3, 3) and
    joints (24, 3) with the pelvis at the origin."""
    g = np.empty_like(local)
    p = np.empty_like(rest)
    g[0] = local[0]
    p[0] = 0.0
    for j in range(1, 24):
        q = SMPL_PARENTS[j]
        g[j] = g[q] @ local[j]
        p[j] = p[q] + g[q] @ (rest[j] - rest[q])
    return g, p


def smpl_targets(world: FloatArray, rest: FloatArray) -> FloatArray:
    """SMPL joint targets (24, 3), pelvis at the origin, from BlazePose world landmarks (33+, 3);
    see :func:`glamr_core.keypoints.smpl_targets_from_blazepose` (rest (24, 3) supplies the
    offsets that are not landmarks)."""
    return np.asarray(smpl_targets_from_blazepose(world, rest), dtype=np.float64)


def swing_ik(targets: FloatArray, rest: FloatArray) -> FloatArray:
    """Local rotations (24, 3, 3) that point the skeleton ``rest`` (24, 3) at ``targets``
    (24, 3, pelvis-relative). See the module docstring."""
    children: dict[int, list[int]] = {j: [] for j in range(24)}
    for j in range(1, 24):
        children[SMPL_PARENTS[j]].append(j)
    g = np.zeros((24, 3, 3))
    p = np.zeros((24, 3))
    idx = [1, 2, 3]  # the root's children (targets are pelvis-relative)
    g[0] = kabsch(rest[idx] - rest[0], targets[idx])
    hinge = {h[0]: h for h in HINGES}
    for j in range(1, 24):
        q = SMPL_PARENTS[j]
        p[j] = p[q] + g[q] @ (rest[j] - rest[q])
        if j == 9:
            kids = [12, 16, 17]
            g[j] = kabsch(rest[kids] - rest[j], targets[kids] - p[j])
        elif j in (13, 14) or not children[j]:
            g[j] = g[q]
        else:
            c = children[j][0]
            g[j] = _swing(g[q] @ (rest[c] - rest[j]), targets[c] - p[j]) @ g[q]
            if j in hinge:
                g[j] = _hinge_twist(g[j], p[j], rest, targets, hinge[j])
    local = np.empty_like(g)
    local[0] = g[0]
    for j in range(1, 24):
        local[j] = g[SMPL_PARENTS[j]].T @ g[j]
    return local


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


@dataclass(frozen=True)
class HmrConfig:
    """Camera-frame SMPL settings.

    Attributes:
        body_model_path: SMPL-format .npz or official .pkl; None: $GLAMR_SMPL_MODEL, else the
            project's default self-made model.
        refine_iterations: Gauss-Newton iterations of the 2D refinement (0: none).
        refine_prior: weight (px per radian) of the prior to the IK limb rotations.
        min_keypoint_confidence: keypoints below this are ignored by PnP and refinement.
        shape_momentum: per-track EMA momentum of the bone lengths.
        shape_ridge: ridge weight of the betas fit (residuals are relative bone-length errors,
            so this is about (relative length noise / prior beta std)^2).
    """

    body_model_path: Path | None = None
    refine_iterations: int = 4
    refine_prior: float = 40.0
    min_keypoint_confidence: float = 0.3
    shape_momentum: float = 0.9
    shape_ridge: float = 2e-3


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
    """Landmarks -> camera-frame SMPL, with per-track shape state."""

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
        st.betas[:nb] = beta
        return st.betas.copy()

    def fit(self, track_id: str, lm: PoseLandmarks, k: CameraIntrinsics) -> HmrResult:
        """Camera-frame SMPL for one person's landmarks in one frame."""
        c = self.config
        if lm.world.shape[0] < 33:
            raise InputDataError(f"need (>=33, 3) world landmarks, got {lm.world.shape}")
        base_rest = self.model.rest_joints(np.zeros(NUM_BETAS))
        targets = smpl_targets(lm.world, base_rest)
        conf_lm = np.minimum(lm.visibility, lm.presence)
        conf = np.ones(24)
        for j, li in zip(LIMB_JOINTS, LIMB_LANDMARKS, strict=True):
            conf[j] = conf_lm[li]
        conf[0] = min(conf_lm[23], conf_lm[24])
        conf[12] = min(conf_lm[11], conf_lm[12])
        betas = self.update_betas(track_id, targets, conf)
        rest = self.model.rest_joints(betas)
        targets = smpl_targets(lm.world, rest)
        local = swing_ik(targets, rest)
        _, joints = forward_kinematics(local, rest)

        kp = lm.image_xyz[list(LIMB_LANDMARKS), :2]
        kc = conf_lm[list(LIMB_LANDMARKS)]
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
            local, t_cam = self._refine(local, rest, t_cam, kp, np.where(use, kc, 0.0), k)
        g, joints = forward_kinematics(local, rest)
        joints_cam = joints + t_cam
        err = np.linalg.norm(project(joints_cam[list(LIMB_JOINTS)], k) - kp, axis=1)
        body_pose = np.stack([_log(local[j]) for j in range(1, 24)])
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
    ) -> tuple[FloatArray, FloatArray]:
        """Damped Gauss-Newton with the analytic Jacobian of the projected limb joints.

        Parameters: root rotation (left increment, camera frame), translation, and right
        increments of the REFINE_JOINTS local rotations; prior on the limb increments.
        """
        c = self.config
        loc = local.copy()
        tt = t.copy()
        n_p = 6 + 3 * len(REFINE_JOINTS)
        acc = np.zeros(n_p)
        sw = np.sqrt(w)
        limbs = list(LIMB_JOINTS)
        lam = 1e-2
        for _ in range(c.refine_iterations):
            g, jts = forward_kinematics(loc, rest)
            pc = jts[limbs] + tt
            z = np.maximum(pc[:, 2], 1e-6)
            uv = np.stack([k.fx * pc[:, 0] / z + k.cx, k.fy * pc[:, 1] / z + k.cy], axis=1)
            r = ((uv - kp) * sw[:, None]).reshape(-1)
            # d(projection)/d(point) (L, 2, 3), weighted
            dproj = np.zeros((len(limbs), 2, 3))
            dproj[:, 0, 0] = k.fx / z
            dproj[:, 0, 2] = -k.fx * pc[:, 0] / z**2
            dproj[:, 1, 1] = k.fy / z
            dproj[:, 1, 2] = -k.fy * pc[:, 1] / z**2
            dproj *= sw[:, None, None]
            # d(point)/d(params) (L, 3, P): root rotation, translation, refined joints
            dp = np.zeros((len(limbs), 3, n_p))
            dp[:, :, 0:3] = -_skew_many(jts[limbs])
            dp[:, :, 3:6] = np.eye(3)
            rel = jts[limbs][:, None, :] - jts[list(REFINE_JOINTS)][None, :, :]  # (L, M, 3)
            blocks = -_skew_many(rel.reshape(-1, 3)).reshape(len(limbs), -1, 3, 3)
            blocks = blocks @ g[list(REFINE_JOINTS)][None]  # (L, M, 3, 3)
            blocks *= _REFINE_ANCESTOR[:, :, None, None]
            dp[:, :, 6:] = blocks.transpose(0, 2, 1, 3).reshape(len(limbs), 3, -1)
            jac = (dproj @ dp).reshape(2 * len(limbs), n_p)
            prior_j = np.zeros((n_p - 6, n_p))
            prior_j[:, 6:] = c.refine_prior * np.eye(n_p - 6)
            jj = np.concatenate([jac, prior_j])
            rr = np.concatenate([r, c.refine_prior * acc[6:]])
            hmat = jj.T @ jj
            step = -np.linalg.solve(hmat + lam * np.diag(np.diag(hmat) + 1e-6), jj.T @ rr)
            acc += step
            loc[0] = _rodrigues(step[0:3]) @ loc[0]
            tt = tt + step[3:6]
            for m, jr in enumerate(REFINE_JOINTS):
                loc[jr] = loc[jr] @ _rodrigues(step[6 + 3 * m : 9 + 3 * m])
        return loc, tt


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
