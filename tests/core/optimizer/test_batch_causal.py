"""The batch solver recovers a known scene; the causal smoother's guarantees."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from glamr_core.errors import ConfigError, InputDataError
from glamr_core.geometry import heading, relative_angle
from glamr_core.optimizer import (
    CausalConfig,
    CausalOptimizer,
    CommittedFrame,
    EnergyWeights,
    SequenceInput,
    SolverConfig,
    frame_inputs,
    initialise,
    initialise_causal,
    solve_batch,
)
from glamr_core.optimizer.evidence import AbsolutePose
from tests.core.optimizer.synthetic import GroundTruth, make_scene, to_gauge_frame


def errors(T_wc: np.ndarray, roots: list[np.ndarray], gt: GroundTruth) -> tuple[float, ...]:
    g = to_gauge_frame(gt)
    e_root = max(np.linalg.norm(r - g.roots[i][1], axis=-1).max() for i, r in enumerate(roots))
    e_cam = np.linalg.norm(T_wc[:, :3, 3] - g.T_world_cam[:, :3, 3], axis=-1).max()
    e_rot = np.degrees(relative_angle(T_wc[:, :3, :3], g.T_world_cam[:, :3, :3])).max()
    return float(e_root), float(e_cam), float(e_rot)


def run_causal(seq: SequenceInput, cfg: CausalConfig, upto: int | None = None
               ) -> list[CommittedFrame]:  # fmt: skip
    opt = CausalOptimizer(seq.intrinsics, cfg)
    out: list[CommittedFrame] = []
    T = seq.num_frames if upto is None else upto
    for t in range(T):
        people = frame_inputs(seq, t)
        out += copy.deepcopy(opt.step(t, t * 33_333_333, people))  # 30 fps
    if upto is None:
        out += opt.finish()
    return out


def person_track(frames: list[CommittedFrame], tid: str) -> np.ndarray:
    return np.stack([q.root_p for f in frames for q in f.people if q.track_id == tid])


def test_batch_recovers_camera_and_trajectory_from_clean_2d() -> None:
    seq, gt = make_scene(T=60, n_people=2)
    # perturb the stage I inputs the initialisation uses: the optimum must not depend on them
    for s in seq.persons:
        s.cam_pos = s.cam_pos * 1.15
    sol = solve_batch(seq)
    assert sol.stats is not None and sol.stats.energy_final < 0.1 * sol.stats.energy_init
    e_root, e_cam, e_rot = errors(sol.T_world_cam, [p.root_p for p in sol.persons], gt)
    assert e_root < 0.03 and e_cam < 0.10 and e_rot < 1.0, (e_root, e_cam, e_rot)
    init = solve_batch(seq, optimise=False)
    assert errors(init.T_world_cam, [p.root_p for p in init.persons], gt)[1] > 3 * e_cam


def test_batch_init_from_the_smoother_or_the_lower_energy_of_both() -> None:
    seq, gt = make_scene(T=60, n_people=2)
    for s in seq.persons:
        s.cam_pos = s.cam_pos * 1.15
    paper = initialise(seq)
    start = initialise_causal(seq, EnergyWeights(), CausalConfig(lag=5, stride=5, window=30))
    # the smoother's result sits in the batch gauge: the first person starts where the
    # paper's initialisation puts them, and it is already close to the truth
    np.testing.assert_allclose(start.persons[0].root_p[0, :2], paper.persons[0].root_p[0, :2],
                               atol=1e-9)  # fmt: skip
    e_start = errors(start.T_world_cam, [p.root_p for p in start.persons], gt)
    e_paper = errors(paper.T_world_cam, [p.root_p for p in paper.persons], gt)
    assert e_start[1] < e_paper[1], (e_start, e_paper)
    sols = {i: solve_batch(seq, init=i, causal=CausalConfig(lag=5, stride=5, window=30))
            for i in ("paper", "causal", "best")}  # fmt: skip
    energy = {i: s.stats.energy_final for i, s in sols.items() if s.stats is not None}
    assert energy["best"] == min(energy["paper"], energy["causal"])
    c = sols["causal"]
    e_root, e_cam, _ = errors(c.T_world_cam, [p.root_p for p in c.persons], gt)
    assert e_root < 0.03 and e_cam < 0.10
    with pytest.raises(InputDataError, match="batch init"):
        solve_batch(seq, init="random")  # type: ignore[arg-type]


def test_with_tf_the_batch_starts_from_the_smoother_whose_hidden_heading_turns_the_short_way(
) -> None:
    """A person hidden for 80 frames turns +38 deg; stage III's psi there says -200 deg. LM
    cannot change a hidden stretch's number of turns, so from the paper's start (stage III's
    heading) the stretch winds about -322 deg; from the smoother's (heading held, bent onto the
    re-entry) +38. With a camera pose from TF on every frame "auto" is the smoother's start;
    without one it is "best" (session 22: suite v2's pan_2p, 203 hidden frames)."""
    seq, gt = make_scene(T=120, n_people=1, hidden=[(0, 20, 100)], kp_noise=1.0)
    ego = seq.persons[0].ego
    dh = np.full(80, np.radians(-200.0) / 80)
    ego[20:100, 9], ego[20:100, 10] = np.cos(dh), np.sin(dh)
    causal = CausalConfig(lag=5, stride=5, window=30)
    truth = np.unwrap(heading(gt.roots[0][0]))

    def hidden_error(init: str) -> float:  # deg, the middle of the stretch, wrapped
        sol = solve_batch(seq, init=init, causal=causal)  # type: ignore[arg-type]
        h = np.unwrap(heading(sol.persons[0].root_R))
        turn = np.degrees((h[99] - h[19]) - (truth[99] - truth[19]))
        assert abs(turn) < 15 or abs(abs(turn) - 360) < 15, turn  # either way it lands
        return float(abs(np.degrees(np.angle(np.exp(1j * (h[60] - truth[60]))))))

    no_tf = {i: solve_batch(seq, init=i, causal=causal).stats for i in ("auto", "best")}
    assert no_tf["auto"] is not None and no_tf["best"] is not None
    assert no_tf["auto"].energy_final == no_tf["best"].energy_final
    seq.camera_evidence = [(AbsolutePose.from_sigmas(gt.T_world_cam[t], 0.01, 0.005, 0.005),)
                           for t in range(seq.num_frames)]  # fmt: skip
    e_paper, e_auto = hidden_error("paper"), hidden_error("auto")
    assert e_auto == hidden_error("causal")
    assert e_auto < 20.0 and e_paper > 90.0, (e_auto, e_paper)


def test_batch_solution_ignores_the_length_of_stage_III_heading_change() -> None:
    """The trained stage III net's (cos, sin) of the heading change have length about 1.9
    (EgoToGlobal reads them through atan2): the batch solution must be the one of unit
    (cos, sin). Before E_reg normalised them, the irreducible residual stalled LM (issue 5:
    pan_1p G-MPJPE 2544 mm, 1505 mm after)."""
    seq, gt = make_scene(T=60, kp_noise=1.0, ego_noise=0.01)
    ref = solve_batch(seq)
    for s in seq.persons:
        s.ego = s.ego.copy()
        s.ego[:, 9:11] *= 1.9
    sol = solve_batch(seq)
    assert ref.stats is not None and sol.stats is not None
    assert sol.stats.energy_final == pytest.approx(ref.stats.energy_final, rel=1e-6)
    e_ref = errors(ref.T_world_cam, [p.root_p for p in ref.persons], gt)
    e_sol = errors(sol.T_world_cam, [p.root_p for p in sol.persons], gt)
    assert np.allclose(e_sol, e_ref, rtol=1e-4, atol=1e-6), (e_sol, e_ref)


def test_lm_beats_adam_at_equal_time() -> None:
    seq, _ = make_scene(T=30, kp_noise=1.0, rot_noise=0.03)
    lm = solve_batch(seq).stats
    adam = solve_batch(seq, solver=SolverConfig(method="adam", adam_iters=50)).stats
    assert lm is not None and adam is not None
    assert lm.energy_final < adam.energy_final


def test_causal_matches_batch_and_commits_every_frame_once() -> None:
    seq, gt = make_scene(T=60, kp_noise=1.0)
    out = run_causal(seq, CausalConfig(lag=10, stride=5, window=30))
    assert [f.index for f in out] == list(range(60))
    e_root, e_cam, e_rot = errors(np.stack([f.T_world_cam for f in out]),
                                  [person_track(out, "p0")], gt)  # fmt: skip
    assert e_root < 0.05 and e_cam < 0.15 and e_rot < 1.5, (e_root, e_cam, e_rot)


def test_committed_frames_never_change_and_depend_only_on_the_past() -> None:
    seq, _ = make_scene(T=48, kp_noise=2.0, rot_noise=0.03, ego_noise=0.002)
    cfg = CausalConfig(lag=8, stride=4, window=24)
    full = run_causal(seq, cfg)
    for upto in (29, 38):
        part = run_causal(seq, cfg, upto=upto)
        assert part and part[-1].index <= upto - 1 - cfg.lag
        for a, b in zip(part, full[: len(part)], strict=True):
            assert a.index == b.index
            np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
            for qa, qb in zip(a.people, b.people, strict=True):
                np.testing.assert_array_equal(qa.root_p, qb.root_p)


def test_world_frame_continuous_across_window_boundaries() -> None:
    seq, gt = make_scene(T=70, kp_noise=1.0)
    out = run_causal(seq, CausalConfig(lag=6, stride=5, window=20))
    cam = np.stack([f.T_world_cam[:3, 3] for f in out])
    root = person_track(out, "p0")
    g = to_gauge_frame(gt)
    # second differences stay at the ground truth's level: no jumps where windows meet
    for est, ref in ((cam, g.T_world_cam[:, :3, 3]), (root, g.roots[0][1])):
        acc = np.linalg.norm(np.diff(est, 2, axis=0), axis=-1)
        acc_gt = np.linalg.norm(np.diff(ref, 2, axis=0), axis=-1)
        assert acc.max() < acc_gt.max() + 0.01, (acc.max(), acc_gt.max())


def test_people_entering_leaving_and_hidden() -> None:
    seq, gt = make_scene(T=70, n_people=2, spans=[(0, 70), (20, 55)], hidden=[(0, 35, 47)],
                         kp_noise=1.0)  # fmt: skip
    out = run_causal(seq, CausalConfig(lag=10, stride=5, window=30))
    assert [f.index for f in out] == list(range(70))
    ids = [[q.track_id for q in f.people] for f in out]
    assert all(i == ["p0"] for i in ids[:20] + ids[55:])
    assert all(sorted(i) == ["p0", "p1"] for i in ids[20:55])
    assert not any(q.visible for f in out[35:47] for q in f.people if q.track_id == "p0")
    g = to_gauge_frame(gt)
    e0 = np.linalg.norm(person_track(out, "p0") - g.roots[0][1], axis=-1)
    e1 = np.linalg.norm(person_track(out, "p1") - g.roots[1][1], axis=-1)
    assert e0.max() < 0.08 and e1.max() < 0.15, (e0.max(), e1.max())


def test_deterministic() -> None:
    seq, _ = make_scene(T=40, kp_noise=2.0, seed=3)
    a = run_causal(seq, CausalConfig(lag=5, stride=5, window=15))
    b = run_causal(seq, CausalConfig(lag=5, stride=5, window=15))
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_array_equal(fa.T_world_cam, fb.T_world_cam)
    s1, s2 = solve_batch(seq), solve_batch(seq)
    np.testing.assert_array_equal(s1.T_world_cam, s2.T_world_cam)


def test_bad_inputs_raise_errors_that_say_what_to_do() -> None:
    seq, _ = make_scene(T=5)
    opt = CausalOptimizer(seq.intrinsics)
    opt.step(0, 0, [])
    with pytest.raises(InputDataError, match="feed every frame"):
        opt.step(2, 2, [])
    with pytest.raises(ConfigError, match="window"):
        CausalConfig(lag=10, stride=5, window=8)
    seq.persons[0].ego = seq.persons[0].ego[:3]
    with pytest.raises(InputDataError, match="PersonSeries 'p0'"):
        solve_batch(seq)


def test_the_causal_optimizer_keeps_a_bounded_number_of_solve_stats(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A live stream solves every stride frames for as long as it runs: the statistics kept
    are the newest STATS_KEPT (a list grew without bound)."""
    from glamr_core.optimizer import causal

    monkeypatch.setattr(causal, "STATS_KEPT", 3)
    seq, _ = make_scene(T=60, n_people=1)
    opt = CausalOptimizer(seq.intrinsics, CausalConfig())
    solves = 0
    for t in range(seq.num_frames):
        before = list(opt.stats)
        opt.step(t, t, frame_inputs(seq, t))
        solves += list(opt.stats) != before
    assert solves > 3 and len(opt.stats) == 3


def test_root_covariances_run_inside_the_solvers_blas_thread_limit(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The covariances factorise the window's normal equations again: outside the solver's
    BLAS limit, threaded OpenBLAS made that the optimizer node's largest CPU cost on a busy
    machine (session 14: 4 of 20 CPU s sampled in cholesky_banded)."""
    from threadpoolctl import threadpool_info, threadpool_limits  # type: ignore[import-untyped]

    from glamr_core.optimizer import causal

    seen: list[int] = []
    inner = causal.root_position_covariances

    def spy(*a: object, **k: object) -> object:
        seen.extend(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
        return inner(*a, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(causal, "root_position_covariances", spy)
    seq, _ = make_scene(T=30, n_people=1)
    with threadpool_limits(2, user_api="blas"):
        run_causal(seq, CausalConfig(lag=5, stride=5, window=15))
        outside = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert seen and set(seen) == {1}, seen
    assert outside and max(outside) == 2


_OFFSET = CausalConfig().lambda_2d_centre  # the causal windows' offset weight (150)


@pytest.mark.parametrize(("posed", "tf_frames", "expected"), [
    (0.0, "all", 0.0),       # the default: a robot's TF on every frame -> no offset term
    (0.0, "some", _OFFSET),  # a window with a frame without a pose keeps the offset term
    (0.0, "none", _OFFSET),
    (None, "all", _OFFSET),  # switched off
    (7.0, "all", 7.0),
])  # fmt: skip
def test_windows_whose_camera_is_known_solve_without_the_offset_term(
    monkeypatch: pytest.MonkeyPatch, posed: float | None, tf_frames: str, expected: float
) -> None:
    """The E_2D offset term keeps bodies on their rays while the camera is solved from the
    people; with an absolute camera pose on every frame of a window it weighs
    ``lambda_2d_centre_with_pose`` (suite v2 with TF: causal G-MPJPE 924 -> 863 mm)."""
    from glamr_core.optimizer import causal

    used: list[float] = []
    inner = causal.solve_window

    def spy(w: object, weights: EnergyWeights, *a: object) -> object:
        used.append(weights.lambda_2d_centre)
        return inner(w, weights, *a)  # type: ignore[arg-type]

    monkeypatch.setattr(causal, "solve_window", spy)
    seq, gt = make_scene(T=30, n_people=1)
    cfg = CausalConfig(lag=5, stride=5, window=15, lambda_2d_centre_with_pose=posed)
    opt = CausalOptimizer(seq.intrinsics, cfg)
    for t in range(seq.num_frames):
        has = tf_frames == "all" or (tf_frames == "some" and t % 4)
        ev = (AbsolutePose.from_sigmas(gt.T_world_cam[t], 0.01, 0.005, 0.005),) if has else ()
        opt.step(t, t, frame_inputs(seq, t), ev)
    assert used and set(used) == {expected}, used
    assert opt.weights.lambda_2d_centre == _OFFSET  # the optimizer's own weights are unchanged


def test_a_negative_offset_weight_with_pose_is_refused() -> None:
    with pytest.raises(ConfigError, match="lambda_2d_centre_with_pose"):
        CausalConfig(lambda_2d_centre_with_pose=-1.0)


def _reentry_scene() -> tuple[SequenceInput, GroundTruth]:
    """p1 is hidden for frames 20-49, seen on 50-52 (a glimpse, as during a pan), hidden again;
    stage II / III invent the wrong motion in the first gap (walking backwards, 3x), so their
    extrapolated root is about 4.8 m off when they are seen again."""
    seq, gt = make_scene(T=80, n_people=2, hidden=[(1, 20, 50), (1, 53, 80)], kp_noise=1.0)
    seq.persons[1].ego[20:50, 0] *= -3.0
    return seq, gt


def _run_reentry(deg: float, tf: bool, no_tf_at: tuple[int, ...] = ()
                 ) -> tuple[np.ndarray, int]:  # fmt: skip
    """p1's committed roots and the re-anchorings, with the true camera as TF evidence (the world
    is then the true one; none on the frames ``no_tf_at``) or without camera evidence (the
    camera is fitted to the people). Through stage III's invented path (hidden_motion
    "stage3"): what the re-anchoring repairs."""
    seq, gt = _reentry_scene()
    opt = CausalOptimizer(seq.intrinsics, CausalConfig(reentry_reanchor_deg=deg,
                                                       hidden_motion="stage3"))  # fmt: skip
    out: list[CommittedFrame] = []
    for t in range(seq.num_frames):
        has = tf and t not in no_tf_at
        ev = (AbsolutePose.from_sigmas(gt.T_world_cam[t], 0.01, 0.005, 0.005),) if has else ()
        out += copy.deepcopy(opt.step(t, t, frame_inputs(seq, t), ev))
    out += opt.finish()
    assert [f.index for f in out] == list(range(80))
    return person_track(out, "p1"), opt.reentry_reanchors


def test_a_person_seen_again_far_from_the_invented_path_is_moved_onto_the_observation() -> None:
    _, gt = _reentry_scene()
    truth = gt.roots[1][1][50:53]
    root, n = _run_reentry(3.0, tf=True)  # the default
    assert n == 1
    # the glimpse: on the observation (stage I's root is exact here) within 5 cm
    err = np.linalg.norm(root[50:53] - truth, axis=-1)
    assert err.max() < 0.05, err.max()
    # the invented stretch's uncommitted frames bend into the observation (steps of 0.3-0.5 m
    # per frame over the last ~15 frames of the gap) instead of one jump of the whole ~4.8 m
    step = np.linalg.norm(np.diff(root[30:53, :2], axis=0), axis=-1)
    assert step.max() < 1.0 and (step > 0.2).sum() >= 8, step
    # without it the window bends the invented path only part of the way (0.27 m)
    root, n = _run_reentry(0.0, tf=True)
    assert n == 0 and np.median(np.linalg.norm(root[50:53] - truth, axis=-1)) > 0.15
    # without camera evidence the camera is fitted to the people: not moved
    _, n = _run_reentry(3.0, tf=False)
    assert n == 0


def _run_impostor(reach_mps: float) -> tuple[list[CommittedFrame], int, np.ndarray]:
    """_reentry_scene, but the person seen on frames 50-52 under p1's id stands 8 m to the side
    of p1 (stage I's re-identification gave someone else p1's id; their keypoints are that
    person's): 30 hidden frames at 30 fps are 1 s, too little to walk 8 m. With the true camera
    as TF evidence. Returns the committed frames, the splits and where the impostor stands."""
    seq, gt = _reentry_scene()
    s = seq.persons[1]
    K = seq.intrinsics.matrix()
    side = np.array([8.0, 0.0, 0.0])  # camera x: to the right
    for k in range(50, 53):
        s.cam_pos[k] = s.cam_pos[k] + side
        x = s.points_local[k] @ s.cam_rot[k].T + s.cam_pos[k]
        s.kp2d[k] = (x[:, :2] / x[:, 2:3]) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    impostor = gt.T_world_cam[50][:3, :3] @ s.cam_pos[50] + gt.T_world_cam[50][:3, 3]
    opt = CausalOptimizer(seq.intrinsics, CausalConfig(reentry_reach_mps=reach_mps))
    out: list[CommittedFrame] = []
    for t in range(seq.num_frames):
        ev = (AbsolutePose.from_sigmas(gt.T_world_cam[t], 0.01, 0.005, 0.005),)
        out += copy.deepcopy(opt.step(t, t * 33_333_333, frame_inputs(seq, t), ev))
    out += opt.finish()
    return out, opt.reentry_splits, impostor


def test_someone_seen_again_too_far_from_where_they_were_last_seen_gets_a_new_id() -> None:
    """CausalConfig.reentry_reach_mps: 8 m in 1 s is out of reach (2 m + 2.5 m/s x 1 s), so the
    person on frames 50-52 is a new one ("p1#1", from frame 50, placed on their own
    observation) and p1's hidden stretch keeps walking instead of being dragged to them."""
    out, splits, impostor = _run_impostor(2.5)
    assert splits == 1
    ids = {f.index: {q.track_id for q in f.people} for f in out}
    assert "p1" in ids[49] and "p1" not in ids[50] and "p1#1" in ids[50]
    assert all("p1#1" not in ids[t] for t in range(50))
    new = person_track(out, "p1#1")
    assert np.linalg.norm(new[0, :2] - impostor[:2]) < 0.3, (new[0], impostor)
    old = person_track(out, "p1")
    assert len(old) == 50
    step = np.linalg.norm(np.diff(old[:, :2], axis=0), axis=-1)
    assert step.max() < 0.15, step.max()  # a walk: about 0.04 m per frame
    # without the limit p1 is dragged across: the same id covers the 8 m in its hidden frames
    out, splits, _ = _run_impostor(0.0)
    assert splits == 0
    old = person_track(out, "p1")
    step = np.linalg.norm(np.diff(old[:53, :2], axis=0), axis=-1)
    assert step.max() > 0.3, step.max()


def test_a_reentry_on_a_frame_without_camera_evidence_is_checked_on_the_next_frame_with_it(
) -> None:  # fmt: skip
    """The frame p1 is seen again has no camera pose (on a fast-panning vtest bag: one frame
    whose image could not decide that the centre held); the next frame has one and p1 is still
    visible: they are re-anchored there, with the re-entry frame, instead of staying 9 m off
    their keypoints for the rest of the run (track 15 of that bag, 664 px median before)."""
    _, gt = _reentry_scene()
    truth = gt.roots[1][1][50:53]
    root, n = _run_reentry(3.0, tf=True, no_tf_at=(50,))
    assert n == 1
    err = np.linalg.norm(root[50:53] - truth, axis=-1)
    assert err.max() < 0.05, err.max()
    # seen again on 50 alone, hidden from 53: nothing visible is left to check on, not moved
    _, n = _run_reentry(3.0, tf=True, no_tf_at=(50, 51, 52))
    assert n == 0


@pytest.mark.parametrize("fps", [30.0, 10.0])
def test_a_hidden_person_moves_on_at_their_last_seen_velocity(fps: float) -> None:
    """hidden_motion "constant_velocity" (the default): through frames without an observation
    the window moves the person at the velocity fitted before the gap, not along stage III's
    invented path (here walking backwards at 3x); "stage3" follows the invention. The walk
    turns at 0.15 rad/s, so a straight line is 0.1 m off after the 40 hidden frames at 30 fps."""
    seq, gt = make_scene(T=80, n_people=2, hidden=[(1, 20, 60)])
    seq.persons[1].ego[20:60, 0] *= -3.0
    truth = gt.roots[1][1]
    dt_ns = round(1e9 / fps)
    err = {}
    for mode in ("constant_velocity", "stage3"):
        opt = CausalOptimizer(seq.intrinsics, CausalConfig(hidden_motion=mode))  # type: ignore[arg-type]
        out: list[CommittedFrame] = []
        for t in range(seq.num_frames):
            ev = (AbsolutePose.from_sigmas(gt.T_world_cam[t], 0.01, 0.005, 0.005),)
            out += copy.deepcopy(opt.step(t, t * dt_ns, frame_inputs(seq, t), ev))
        out += opt.finish()
        root = person_track(out, "p1")
        err[mode] = np.linalg.norm(root[20:50, :2] - truth[20:50, :2], axis=-1)
        if mode == "constant_velocity":
            # the committed hidden steps are the last seen velocity: equal steps on a line
            steps = np.diff(root[20:50, :2], axis=0)
            assert np.abs(steps - steps.mean(0)).max() < 0.01, steps
            step_before = (truth[19, :2] - truth[4, :2]) / 15  # the walk's, per frame
            assert np.linalg.norm(steps.mean(0) - step_before) < 0.05 * np.linalg.norm(step_before)
    assert err["constant_velocity"].max() < 0.25, err["constant_velocity"]
    assert err["stage3"].max() > 1.0, err["stage3"]


def test_bad_hidden_motion_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="hidden_motion"):
        CausalConfig(hidden_motion="kalman")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="hidden_velocity_span_s"):
        CausalConfig(hidden_velocity_span_s=0.0)


def test_without_a_camera_pose_the_hidden_stretch_keeps_stage_iii_unless_asked() -> None:
    """hidden_motion_needs_pose (default): where the camera is fitted to the people, stage III's
    path, exactly; with the gate off the constant velocity applies there too."""
    seq, _ = make_scene(T=60, n_people=2, hidden=[(1, 20, 45)])
    seq.persons[1].ego[20:45, 0] *= -3.0
    runs = {}
    for key, cfg in {"stage3": CausalConfig(hidden_motion="stage3"), "default": CausalConfig(),
                     "ungated": CausalConfig(hidden_motion_needs_pose=False)}.items():
        runs[key] = person_track(run_causal(seq, cfg), "p1")
    assert np.array_equal(runs["default"], runs["stage3"])
    assert np.abs(runs["ungated"] - runs["stage3"]).max() > 0.5
