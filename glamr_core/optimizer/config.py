"""Typed configuration of stage IV (global optimisation): energy weights, solver, causal window.

Defaults are the paper's values where the paper gives them (GLAMR, Yuan et al. 2022, 3DPW /
H36M settings: lambda = (1, 1e5, 100, 1e4, 1e5) for (2D, traj, reg, cam, pen), w_t = 0,
w_psi = (3, 10, 1e4, 5, 1e4) for (dx, dy, z, dphi, eta)); the sub-weights inside E_cam and the
robust-kernel scale are this project's choices, documented per field. Energies are sums over
frames (not means), so a window and the whole sequence weight the terms alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from glamr_core.errors import ConfigError

BatchInit = Literal["paper", "causal", "best", "auto"]
"""Where the batch reference's LM starts (glamr_core.optimizer.batch.solve_batch): "paper" =
``initialise`` (the paper's appendix), "causal" = ``initialise_causal`` (the fixed-lag smoother's
result), "best" = LM from both, the lower final energy kept (the same function for both, so no
ground truth is involved), "auto" = "causal" when a frame has a camera pose from TF (the world is
then the fixed frame), else "best".

Why "auto" (session 22): with TF both starts have the same cameras and differ only in the
people's hidden stretches, where the paper's start follows stage III's integrated heading and
the smoother's holds the heading and bends it onto the re-entry. LM cannot change how many turns
a stretch's heading makes between two observations (E_reg's steps compare heading changes
modulo 2 pi), and E_reg's hidden-frame weight (``reg_hidden_factor`` 0.03) leaves the choice to
the rest of the energy: on suite v2's pan_2p a person hidden for 203 frames turned 98 deg; from
the paper's start LM made it -253 deg, from the smoother's +107, and "best" kept the former by
140 in an energy of 1.77e6 (the other person's fit). Batch G-MPJPE with TF, 600 frames: v2
644.2 -> 461.3 mm, held-out kinds 327.5 -> 325.4, v1 1195.5 -> 1148.9; without TF the smoother's
start alone is worse (v1 2358.6 -> 2889.8, held-out kinds 859.1 -> 1067.6), so "best" stays
there. One LM run instead of two with TF."""


@dataclass(frozen=True)
class EnergyWeights:
    """Weights of E = l2d E_2D + l_traj E_traj + l_reg E_reg + l_cam E_cam + l_pen E_pen
    (+ the optional extension l_vo E_vo, image-based camera rotation)."""

    lambda_2d: float = 1.0
    """Weight of the robust 2D reprojection term E_2D (pixels^2 after the kernel)."""
    lambda_traj: float = 1e5
    """Weight of E_traj: the world root, seen through the camera, vs stage I's camera-frame root."""
    lambda_reg: float = 100.0
    """Weight of E_reg: the optimised egocentric trajectory vs stage III's prediction."""
    lambda_cam: float = 1e4
    """Weight of E_cam (uprightness + rotation / translation smoothness)."""
    lambda_pen: float = 1e5
    """Weight of E_pen (sphere overlap between different people, metres^2). 0 disables it."""

    lambda_2d_centre: float = 0.0
    """Weight of E_2D's per-person offset (an extension beyond the paper; 0 here, the batch
    reference keeps the paper's energy; the causal windows use CausalConfig.lambda_2d_centre): the
    confidence-weighted mean over a person's keypoints of the reprojection residual (pixels),
    squared, under a Geman-McClure kernel of scale ``centre_sigma`` (energy.res_2d_centre).
    It puts each body on its image rays without making the body's size decide its depth."""
    centre_sigma: float | None = 30.0
    """Geman-McClure scale of the offset term, pixels (None = least squares)."""
    lambda_2d_size: float = 0.0
    """Weight of E_2D's size cue (an extension beyond the paper; 0 here, the causal windows use
    CausalConfig.lambda_2d_size): the log of a body's projected
    image size over its observed size (keypoints' weighted RMS spread about their centroid),
    squared, under a Geman-McClure kernel of scale ``size_sigma`` (energy.res_2d_size): the
    depth at which stage I's body looks as large as it does, without the body's orientation
    or pose errors pulling on the root as the full E_2D would."""
    size_sigma: float | None = 1.0
    """Geman-McClure scale of the size term (log size ratio; None = least squares)."""
    traj_w_rot: float = 0.3
    """E_traj rotation weight w_r on the 6D difference of camera-frame root orientations. 0.3
    (1 before session 16): stage I's orientations of small, distant people lean towards the
    camera as a group, and at 1 that lean set the camera's pitch (the demo bag: 12.3 deg
    against the 17.8 deg of stage I's own feet; people reprojected 7.8 / 18.5 px median / p90
    off their keypoints, 6.1 / 13.0 at 0.3; 5.6 / 12.6 with the re-entry re-anchoring of
    CausalConfig.reentry_reanchor_deg too); at 0.3: 14.5 deg. The synthetic suites (600 frames,
    causal G-MPJPE): v2 -4.0 %, held-out kinds -3.1 %, v1 +1.6 %; 0.1 was better on the demo,
    v2 and held-out, but v1 +16 % (docs/optimizer.md, session 16)."""
    traj_w_trans: float = 0.0
    """E_traj translation weight w_t (paper: 0, camera-frame depth from HMR is too noisy)."""
    traj_w_depth: float = 0.0
    """E_traj depth weight (an extension beyond the paper): the relative error
    ``(z_cam - z_hmr) / z_hmr`` of the root's depth seen through the camera against stage I's
    camera-frame root, squared, under a Geman-McClure kernel of scale ``depth_sigma``. The
    along-ray tie the paper's w_t = 0 leaves out (energy.res_depth)."""
    depth_sigma: float | None = 0.3
    """Geman-McClure scale of the depth term (relative depth error; None = least squares)."""
    traj_sigma: float | None = 0.5
    """Geman-McClure scale on each E_traj residual component (6D units); None = plain least
    squares (the paper). 0.5 (about 30 deg) downweights stage I's front/back orientation
    flips (docs/optimizer.md, "Why the defaults")."""

    w_psi: tuple[float, float, float, float, float] = (3.0, 10.0, 1e4, 5.0, 1e4)
    """E_reg weights for (dx, dy, z, dphi, eta); the residuals are scaled by ``fps_scale``."""
    reg_hidden_factor: float = 0.03
    """Multiplier of the E_reg weights at frames where the person is not visible: stage II
    invented the body motion there, so stage III's path through a gap is a weak guess, and a
    low weight lets the observations at both ends of the gap bend it (1 = the paper). The
    causal smoother uses its own value (CausalConfig.reg_hidden_factor): it commits a gap's
    frames before the gap's end is seen. Chosen on validation draws of suite v2
    (docs/optimizer.md, "Why the defaults")."""
    reg_hidden_ramp: float = 0.0
    """Frames over which the hidden-frame E_reg weight falls from 1 to ``reg_hidden_factor``
    with the distance d to the person's nearest visible frame in the window:
    ``f + (1 - f) exp(-d / ramp)`` (the invented motion is surer near the observations).
    0 = a step: every hidden frame weighs ``reg_hidden_factor`` (the default; ramps were worse
    on the validation draws: docs/optimizer.md, "Why the defaults")."""
    fps_scale: float = 30.0
    """Egocentric residuals are multiplied by this (per-frame steps -> per-second), as in the
    reference code."""

    cam_w_up: float = 1.0
    """Uprightness: energy cam_w_up * (1 + <C_y, Z>) per frame (C_y = camera y axis = image
    down, so an upright camera has <C_y, Z> = -1 and costs 0)."""
    cam_w_rot_acc: float = 1e-2
    """Camera rotation smoothness: squared second difference of the 6D of R_world_cam, times
    fps^2, per frame."""
    cam_w_trans_acc: float = 1e-2
    """Camera translation smoothness: squared second difference of the camera centre (m),
    times fps^2, per frame."""
    cam_w_rot_vel: float = 0.0
    """Optional first-order (velocity) rotation smoothness, times fps (the reference code's
    form); 0 by default because it biases towards a static camera."""
    cam_w_trans_vel: float = 0.0
    """Optional first-order camera-centre smoothness, times fps; 0 by default (see above)."""

    cam_gap_factor: float = 1.0
    """Multiplier of the camera acceleration weights at frames where nobody is visible
    (< 1 lets the camera re-lock with a bend inside an unobserved stretch instead of dragging
    the people). 1: with the learned stage III, whose path through a long gap reads invented
    motion, a camera that stays smooth through the gap is the better guess (docs/optimizer.md,
    "Why the defaults")."""
    cam_w_hold: float = 0.0
    """First-difference penalty (times fps) on the camera at frames where nobody is visible:
    the paper's "hold the last value when nobody is visible" as a prior, so that a gap without
    observations does not extrapolate the camera at constant velocity. 0 by default: a real
    camera keeps moving while nobody is visible (docs/optimizer.md, "Why the defaults")."""

    kp_sigma: float = 100.0
    """Geman-McClure scale in pixels for E_2D (reference code: 100)."""
    kp_min_conf: float = 0.3
    """Keypoints with confidence below this are ignored (reference code: 0.3)."""
    gauge_weight: float = 1e6
    """Weight holding the first person's start xy (m^2) and heading (rad^2) at their initial
    values: the energy is invariant to moving the whole scene in xy / yaw, this fixes it."""
    trajectory_space: Literal["egocentric", "global"] = "egocentric"
    """"egocentric" = the paper's E_reg on psi; "global" = the Table-5 ablation that
    regularises the global 6-DoF root (velocity and absolute rotation) instead."""

    lambda_vo: float = 1e10
    """Weight of E_vo (an extension beyond the paper, as SLAHMR / TRAM use image-based camera
    motion): ``|6D(R_world_cam(t-1)^T R_world_cam(t)) - 6D(D_t)|^2`` per frame with a measured
    background rotation D_t (glamr_core.types.CameraDelta, stage I's
    glamr_core.perception.camera_motion). On whenever frames carry measurements (image input);
    observation-level input has none, so the term is absent there. 0 disables it. Stiff, because
    the people's 2D / trajectory terms pull the camera with forces that only a stiff term
    resists, and the measurement is far better than they are (docs/optimizer.md, "Why the
    defaults")."""
    vo_sigma: float | None = 0.05
    """Geman-McClure scale on each E_vo residual component (6D units, about 2 deg): a wrong
    measurement (a cut, a moving background) is downweighted; None = plain least squares."""
    vo_hold_weight: float = 1e10
    """Causal smoother with measurements in the window: a committed frame that is still inside
    the window keeps its committed camera rotation (6D, squared, this weight). Without it each
    solve may turn the whole (rigidly measured) camera chain against the people, and the
    committed stream, a concatenation of solves, jumps by that turn. 0 disables it."""
    cam_w_fixed_centre: float = 100.0
    """Weight of the held-centre camera evidence (glamr_core.optimizer.evidence.CentreHold; the
    optimizer's ``camera_dof: rotation_only`` adds it to every frame): energy lambda_cam *
    cam_w_fixed_centre *
    fps^2 |c_t - c_{t-1}|^2 per frame (camera centre steps, metres). 100 (1 before session
    13): with E_2D's offset and size terms in the causal windows, 1 let the people's rays move
    a held camera 0.35 m in a 30-frame test scene; 100 holds it to 4 mm."""
    lambda_abs: float = 1e6
    """Weight of E_abs, the camera pose from a robot's TF (glamr_core.optimizer.evidence.
    AbsolutePose): ``lambda_abs * e^T Sigma^-1 e`` per frame with that evidence (e: the pose
    error, whitened by the evidence's covariance, so a one-sigma error costs lambda_abs). Only
    frames with TF have the term. 0 ignores the poses' energy (they still place the world)."""

    def __post_init__(self) -> None:
        for name in (
            "lambda_2d",
            "lambda_traj",
            "lambda_reg",
            "reg_hidden_factor",
            "reg_hidden_ramp",
            "lambda_cam",
            "lambda_pen",
            "lambda_2d_centre",
            "lambda_2d_size",
            "traj_w_rot",
            "traj_w_trans",
            "traj_w_depth",
            "fps_scale",
            "cam_w_up",
            "cam_w_rot_acc",
            "cam_w_trans_acc",
            "cam_w_rot_vel",
            "cam_w_trans_vel",
            "gauge_weight",
            "lambda_vo",
            "vo_hold_weight",
            "cam_w_fixed_centre",
            "lambda_abs",
        ):
            if getattr(self, name) < 0:
                raise ConfigError(f"EnergyWeights.{name} must be >= 0, got {getattr(self, name)}")
        if len(self.w_psi) != 5 or min(self.w_psi) < 0:
            raise ConfigError(f"EnergyWeights.w_psi must be 5 weights >= 0, got {self.w_psi}")
        if self.kp_sigma <= 0:
            raise ConfigError(f"EnergyWeights.kp_sigma must be > 0 pixels, got {self.kp_sigma}")
        if self.size_sigma is not None and self.size_sigma <= 0:
            raise ConfigError(
                f"EnergyWeights.size_sigma must be > 0 or None, got {self.size_sigma}"
            )
        if self.centre_sigma is not None and self.centre_sigma <= 0:
            raise ConfigError(
                f"EnergyWeights.centre_sigma must be > 0 or None, got {self.centre_sigma}"
            )
        if self.depth_sigma is not None and self.depth_sigma <= 0:
            raise ConfigError(
                f"EnergyWeights.depth_sigma must be > 0 or None, got {self.depth_sigma}"
            )
        if self.vo_sigma is not None and self.vo_sigma <= 0:
            raise ConfigError(f"EnergyWeights.vo_sigma must be > 0 or None, got {self.vo_sigma}")
        if self.trajectory_space not in ("egocentric", "global"):
            raise ConfigError(
                f"trajectory_space must be 'egocentric' or 'global', got {self.trajectory_space!r}"
            )


@dataclass(frozen=True)
class SolverConfig:
    """How a window (or the whole sequence) is minimised."""

    method: Literal["lm", "adam"] = "lm"
    """"lm" = Levenberg-Marquardt / IRLS on the banded normal equations (default);
    "adam" = the paper's first-order Adam (for comparison)."""
    max_iters: int = 15
    """LM: maximum accepted + rejected iterations."""
    rel_tol: float = 1e-5
    """LM: stop when an accepted step lowers the energy by less than this fraction."""
    damping_init: float = 1e-4
    """LM: initial damping mu (relative to the diagonal of J^T J)."""
    adam_iters: int = 500
    """Adam: iterations (paper: 500)."""
    adam_lr: float = 1e-3
    """Adam: learning rate on the tangent-space increments (paper: 1e-3)."""
    pen_gate_m: float = 1.5
    """E_pen is only evaluated for pairs of people whose pelvises are closer than this (m) at
    the start of a solve."""
    blas_threads: int | None = 1
    """Threads the BLAS library (OpenBLAS under numpy / scipy) may use during a solve; None
    leaves the library's setting. 1 by default: threaded BLAS on these small banded systems is
    orders of magnitude slower under load (docs/optimizer.md, "Why the defaults")."""

    def __post_init__(self) -> None:
        if self.method not in ("lm", "adam"):
            raise ConfigError(f"SolverConfig.method must be 'lm' or 'adam', got {self.method!r}")
        if self.max_iters < 1 or self.adam_iters < 1:
            raise ConfigError("SolverConfig.max_iters and adam_iters must be >= 1")
        if self.blas_threads is not None and self.blas_threads < 1:
            raise ConfigError(
                f"SolverConfig.blas_threads must be >= 1 or None, got {self.blas_threads}"
            )


def batch_solver_config() -> SolverConfig:
    """The whole-sequence (batch) solver: 200 LM iterations (it stops earlier at ``rel_tol``);
    from the per-frame camera initialisation 15 were not enough (docs/optimizer.md, "Why the
    defaults")."""
    return SolverConfig(max_iters=200)


@dataclass(frozen=True)
class CausalConfig:
    """The fixed-lag smoother (DESIGN.md, causal variant)."""

    lag: int = 10
    """L: a frame is committed once frames up to t + L have been seen."""
    stride: int = 5
    """S: the window is re-optimised every S new frames."""
    window: int = 45
    """W: frames re-optimised per solve (committed ones included, anchored); the two frames
    before the window are frozen and couple to it."""
    anchor_weight: float = 0.0
    """Weight of the prior pulling a committed frame that is still inside the window towards
    its committed camera / root (6D rotation and metres, squared). 0 by default: any stiffness
    re-introduces the drift of freezing, and it does not reduce the frame-to-frame jumps of the
    committed stream (docs/optimizer.md, "Why the defaults")."""
    reg_hidden_factor: float = 1.0
    """Replaces EnergyWeights.reg_hidden_factor in the causal windows. 1 (the paper's uniform
    E_reg): the window commits frames of a gap before the gap's end is observed, so a cheap
    path there only lets the last ``lag`` frames of the gap kink when the person reappears
    (docs/optimizer.md, "Why the defaults")."""
    lambda_2d_centre: float = 150.0
    """Replaces EnergyWeights.lambda_2d_centre in the causal windows: E_2D's per-person offset
    (each body on its image rays). With ``lambda_2d_size`` it brings the committed output near
    stage I's 2D keypoints (the demo bag: 16.0 / 34.4 px median / p90 without, 6.2 / 14.4
    with at session 13). The strongest tie the committed roots' smoothness allows: a stronger
    one passes the keypoints' noise to the roots at commit boundaries
    (test_world_frame_continuous_across_window_boundaries: 10 mm above the truth's largest
    second difference allowed; 8.3 mm at 100, 9.6 at 150, 10.4 at 200, 14.0 at 1000). 100
    before session 19; 150 moved the demo from 5.55 / 12.6 to 4.8 / 10.6 px and a tilt + pan
    vtest bag from 7.5 / 21.9 to 7.2 / 21.8 px (docs/optimizer.md, session 19)."""
    lambda_2d_size: float = 1e5
    """Replaces EnergyWeights.lambda_2d_size in the causal windows: E_2D's size cue (the depth
    at which stage I's body looks as large as it does). Without it the offset term alone lets
    the scene shrink (the demo's people at 0.57x stage I's depth)."""
    lambda_2d_centre_with_pose: float | None = 0.0
    """Replaces ``lambda_2d_centre`` in a window whose every frame has an absolute camera pose
    (a robot's TF). The offset term keeps the bodies on their image rays while the camera's
    pitch is solved from the people; with the camera known, E_2D does that already, and the
    offset's pull on each person's mean keypoint residual moves the root with stage I's pose and
    size errors (suite v2 with TF, exact camera: committed roots of visible people 0.21 -> 0.12 m
    median; docs/optimizer.md, session 17). None = ``lambda_2d_centre`` everywhere."""
    commit_measured_rotation: bool = True
    """A committed frame whose camera rotation was measured (E_vo's RelativeRotation, relative
    to the frame before, itself committed) is committed with exactly that rotation after the
    previous committed camera, where the solve kept it within ``vo_sigma`` (6D) of the
    measurement (a measurement the robust kernel rejected keeps the solved rotation). Without
    it, the people's pull leaves each new frame a small bias off the measurement (E_vo is
    soft), the hold of committed cameras (vo_hold_weight) integrates it, and the committed
    rotation drifts: 0.65 deg median on the demo bag (0.003 deg per frame, the measurement
    itself is good to 0.0025). The people and the camera centre stay the solve's; the rotation
    changes by the bias since the last commit (hundredths of a degree). Frames with an absolute
    pose (TF) keep the solve's camera."""
    reentry_reanchor_deg: float = 3.0
    """A person seen again after frames without an observation (stage II invented the motion in
    between) whose extrapolated root lies more than this angle (degrees, seen from the camera
    centre) off the ray of stage I's root is moved onto stage I's camera-frame root (xy and
    heading) for the warm start; the uncommitted frames of the hidden stretch move with it,
    ramped from the last committed or visible frame, and E_reg's steps through them weigh
    ``reentry_gap_reg_factor``, so the window bends the invented path into the observation.
    Without it the robust 2D kernels (``centre_sigma`` 30 px, ``kp_sigma`` 100 px) treat the
    new observations as outliers and the person stays where the invented path put them: on a
    fast-panning vtest bag people coming back into view were committed 200-570 px from their
    keypoints (reprojection median / p90 15.4 / 283 px; 7.8 / 23.7 with it). 3 deg is about
    30 px at a 600 px focal, the offset kernel's scale; 6 and 10 deg kept less of the gain.
    Only on frames whose camera is known without the people (a TF pose, or a measured
    rotation about a held centre): where the camera is fitted to the people themselves,
    moving a person onto it made the synthetic suite's one-person sequences worse. With TF on
    suite v2: causal G-MPJPE 921.5 -> 924.3 mm, W-MPJPE-100 541.9 -> 538.2.
    docs/optimizer.md, session 16. A person seen again on a frame without such a camera (one
    frame whose image could not decide that the centre held) is checked on the next frame
    with one while they stay visible (session 20: on the fast-pan bag one such re-entry left a
    person 9 m off their keypoints, 664 px, for the rest of the run). 0 disables it."""
    reentry_reach_mps: float = 2.5
    """Walking reach of a person seen again (``reentry_reanchor_deg``): this speed times the
    time since they were last seen (a frame of the window), plus ``reentry_reach_m``. Out of
    reach, they are taken for someone else: from that frame on their inputs are a new person
    with the id ``<id>#<k>`` (glamr_core.types.split_origin), placed at stage I's root, and the
    old id's hidden stretch keeps its own path and ends. Out of reach means: no point of stage
    I's ray (the bearing of the return) is within reach of where they were last seen, or both
    stage I's root and the point of that ray at the distance their image size gives (the RMS
    spread of the keypoints shared with their last sight) are out of reach. Either distance
    alone jumps by 25-45 % between frames for a small person (the demo: stage I 15.1 m, then
    8.6 m on a return half a second later at the same box height; another track's keypoint
    spread 24 % smaller at the same stage I depth), and judged on one alone the same person was
    split off. Stage I's re-identification gates in the image; on the fast-pan vtest bag a
    wrong one made one id cover 23 m in 3.5 s (track 6: 11.8 m deep, then 32.4 m, its keypoint
    spread half as large), its committed hidden frames stepping by up to 25 m. 0 = never split
    (before session 24)."""
    reentry_reach_m: float = 2.0
    """See ``reentry_reach_mps``."""
    reentry_gap_reg_factor: float = 0.01
    """Multiplier of E_reg's steps into the re-anchored frames of ``reentry_reanchor_deg`` (the
    invented stretch and the first frame seen again): their planar step (dx, dy, heading change;
    height and tilt keep their weight). At 1 the invented path's shape pulls the person back off
    the observation (fast pan 11.9 / 71.0 px); 0.1: 8.0 / 23.3; 0.01: 7.8 / 23.7."""
    hidden_motion: Literal["constant_velocity", "stage3"] = "constant_velocity"
    """How the window moves a person through frames without an observation after they were
    seen. "constant_velocity": E_reg's planar step (dx, dy, heading change) of each such frame is
    the person's world velocity at their last visible frame (a line fit over
    ``hidden_velocity_span_s``), heading held; height, tilt and body pose stay stage II / III's.
    "stage3": stage III's psi, as the paper (its batch method interpolates between the
    observations around a gap; the causal window has only the past, and stage II / III's
    invented walk went 4.7 m wrong after 120 hidden frames, farther than holding the person
    still). Suite v2 with the exact camera, root xy median / p90 after 31-60 hidden frames:
    1.01 / 1.79 m with stage3, 0.31 / 0.71 with a constant velocity; after 61-120: 1.97 / 4.28
    and 0.62 / 1.37 (docs/optimizer.md, session 18)."""
    hidden_motion_needs_pose: bool = True
    """``hidden_motion`` "constant_velocity" only on frames with an absolute camera pose (a
    robot's TF); stage III's psi on the others. Measured (causal G-MPJPE, 600 frames, session
    18): with TF, v2 +0.3 %, held-out kinds -3 %, v1 -14 %; where the camera is fitted to the
    people, v2 -20 % but held-out kinds +10 % and v1 +37 %, so it is not used there. Likely
    cause (one sequence traced): without camera evidence there is no re-entry re-anchoring, and
    a person extrapolated far off stays there after being seen again (v1 pan_2p: 15-18 m)."""
    hidden_velocity_span_s: float = 0.5
    """Seconds of the person's track before they were last seen over which the velocity of
    ``hidden_motion`` is fitted (within the current segment)."""
    hidden_max_speed: float = 2.5
    """m/s cap of that velocity (a brisk walk is 1.5-2 m/s), against a fit over a few frames of
    depth noise."""
    solver: SolverConfig = field(default_factory=lambda: SolverConfig(max_iters=10, rel_tol=1e-4))
    """Solver for each window: warm-started LM, stopping at a relative decrease of 1e-4 (a
    looser stop costs accuracy: docs/optimizer.md, "Why the defaults")."""

    def __post_init__(self) -> None:
        if self.lag < 0 or self.stride < 1:
            raise ConfigError(f"CausalConfig needs lag >= 0 and stride >= 1, got {self}")
        if self.window < self.lag + self.stride:
            raise ConfigError(
                f"CausalConfig.window ({self.window}) must be >= lag + stride "
                f"({self.lag + self.stride}): every frame must be solved before it is committed"
            )
        if min(self.reentry_reanchor_deg, self.reentry_gap_reg_factor) < 0:
            raise ConfigError(
                "CausalConfig.reentry_reanchor_deg / reentry_gap_reg_factor must be >= 0, got "
                f"{self.reentry_reanchor_deg} / {self.reentry_gap_reg_factor}"
            )
        if self.lambda_2d_centre_with_pose is not None and not (
                self.lambda_2d_centre_with_pose >= 0):  # fmt: skip
            raise ConfigError("CausalConfig.lambda_2d_centre_with_pose must be >= 0 or None, "
                              f"got {self.lambda_2d_centre_with_pose}")  # fmt: skip
        if min(self.lambda_2d_centre, self.lambda_2d_size) < 0:
            raise ConfigError(
                "CausalConfig.lambda_2d_centre / lambda_2d_size must be >= 0, got "
                f"{self.lambda_2d_centre} / {self.lambda_2d_size}"
            )
        if self.reg_hidden_factor < 0:
            raise ConfigError(
                f"CausalConfig.reg_hidden_factor must be >= 0, got {self.reg_hidden_factor}"
            )
        if self.anchor_weight < 0:
            raise ConfigError(f"CausalConfig.anchor_weight must be >= 0, got {self.anchor_weight}")
        if self.reentry_reach_mps < 0 or self.reentry_reach_m < 0:
            raise ConfigError("CausalConfig.reentry_reach_mps and reentry_reach_m must be >= 0")
        if self.hidden_motion not in ("constant_velocity", "stage3"):
            raise ConfigError("CausalConfig.hidden_motion must be 'constant_velocity' or "
                              f"'stage3', got {self.hidden_motion!r}")  # fmt: skip
        if not (self.hidden_velocity_span_s > 0 and self.hidden_max_speed >= 0):
            raise ConfigError(
                "CausalConfig.hidden_velocity_span_s must be > 0 and hidden_max_speed >= 0, got "
                f"{self.hidden_velocity_span_s} / {self.hidden_max_speed}"
            )
