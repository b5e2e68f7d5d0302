"""glamr_core.stages with measured camera rotations (FrameObservations.camera_delta): forwarded
through stages II and III, used by stage IV only when relative to its previous frame, followed
by the committed camera (causal, message precision, batch)."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from glamr_core.config import GlamrConfig
from glamr_core.geometry import axis_angle_to_matrix
from glamr_core.report import camera_rotation_errors
from glamr_core.stages import (
    InfillerStageConfig,
    OptimizerStage,
    StreamingChain,
    TrajectoryStageConfig,
    camera_evidence_series,
    run_batch,
)
from glamr_core.types import CameraDelta, FrameObservations
from tests.core.test_stages import _frames

CFG = GlamrConfig(
    infiller=InfillerStageConfig(method="linear", lag=3),
    traj_pred=TrajectoryStageConfig(method="static"),
)
STEP = axis_angle_to_matrix(np.array([0.0, np.radians(0.5), 0.0]))  # a 0.5 deg pan per frame


def _with_deltas(frames: list[FrameObservations], skip: int = -1) -> list[FrameObservations]:
    """Each frame (but the first and ``skip``) carries the 0.5 deg step from its predecessor."""
    out = []
    for t, f in enumerate(frames):
        cd = None
        if t > 0 and t != skip:
            cd = CameraDelta(STEP.copy(), frames[t - 1].stamp_ns, 100, 0.2)
        out.append(dataclasses.replace(f, camera_delta=cd))
    return out


def _truth(n: int) -> list[np.ndarray]:
    R = [np.eye(3)]
    for _ in range(n - 1):
        R.append(R[-1] @ STEP)
    return R


def test_deltas_flow_to_stage_iv_and_the_camera_follows_them() -> None:
    torch.set_num_threads(1)
    frames = _with_deltas(_frames(30, {"a": range(30), "b": range(5, 20)}), skip=12)
    chain = StreamingChain(CFG)
    out = chain.run(frames)
    assert [f.frame_index for f in out] == list(range(30))
    assert chain.stage4.camera_deltas == 28  # 29 measurements, one missing (frame 12)
    err = camera_rotation_errors([f.T_world_cam for f in out], _truth(30))
    # frame 12's step has no measurement (the people alone decide it): a small jump there
    assert np.median(err) < 0.05 and err[:12].max() < 0.02, err
    plain = StreamingChain(CFG).run(_frames(30, {"a": range(30), "b": range(5, 20)}))
    err0 = camera_rotation_errors([f.T_world_cam for f in plain], _truth(30))
    assert np.median(err0) > 2.0  # the static people say "the camera stands still"
    # the graph's message precision (quaternion round trip) changes nothing that matters
    out_m = StreamingChain(CFG, message_precision=True).run(frames)
    err_m = camera_rotation_errors([f.T_world_cam for f in out_m], _truth(30))
    assert np.abs(err_m - err).max() < 1e-3


def test_a_delta_not_relative_to_the_previous_frame_is_ignored() -> None:
    frames = _with_deltas(_frames(12, {"a": range(12)}))
    # frame 6 claims to be relative to a frame stage IV never saw (frames lost upstream)
    frames[6] = dataclasses.replace(
        frames[6], camera_delta=dataclasses.replace(frames[6].camera_delta, prev_stamp_ns=1)
    )
    chain = StreamingChain(CFG)
    chain.run(frames)
    assert chain.stage4.camera_deltas == 10
    ev = camera_evidence_series(frames, OptimizerStage(CFG.optimizer))
    assert [len(e) for e in ev] == [0] + [1] * 5 + [0] + [1] * 5
    assert all(not e for e in camera_evidence_series(_frames(5, {"a": range(5)}),
                                                     OptimizerStage(CFG.optimizer)))  # fmt: skip
    held = OptimizerStage(dataclasses.replace(CFG.optimizer, camera_dof="rotation_only"))
    assert [len(e) for e in camera_evidence_series(frames, held)] == (
        [1] + [2] * 5 + [1] + [2] * 5
    )


def test_batch_follows_the_deltas() -> None:
    torch.set_num_threads(1)
    frames = _with_deltas(_frames(30, {"a": range(30), "b": range(5, 20)}))
    out = run_batch(frames, CFG).frames
    err = camera_rotation_errors([f.T_world_cam for f in out], _truth(30))
    assert err.max() < 0.02, err


def _centre_travel(out: list) -> float:  # type: ignore[type-arg]
    c = np.array([f.T_world_cam[:3, 3] for f in out])
    return float(np.linalg.norm(c - c[0], axis=1).max())


def test_an_image_verdict_still_holds_the_centre_by_default_and_free_ignores_it() -> None:
    from glamr_core.optimizer.evidence import CentreHold, RelativeRotation
    from glamr_core.stages import measured_rotation

    d = CameraDelta(STEP.copy(), 7, 100, 0.2, "still", 0.01)
    ev = measured_rotation(d)
    assert isinstance(ev[0], RelativeRotation) and ev[1] == CentreHold(prev_stamp_ns=7)
    assert len(measured_rotation(d, hold_centre=False)) == 1
    assert len(measured_rotation(dataclasses.replace(d, centre="moved"))) == 1
    assert len(measured_rotation(dataclasses.replace(d, centre="unknown"))) == 1
    people = {"a": range(30), "b": range(5, 20)}
    still = [dataclasses.replace(f, camera_delta=dataclasses.replace(f.camera_delta,
                                                                     centre="still"))
             if f.camera_delta else f for f in _with_deltas(_frames(30, people))]  # fmt: skip
    auto = StreamingChain(CFG)
    held = auto.run(still)
    assert auto.stage4.centre_holds == 29
    free_cfg = dataclasses.replace(CFG, optimizer=dataclasses.replace(CFG.optimizer,
                                                                      camera_dof="free"))
    free = StreamingChain(free_cfg)
    loose = free.run(still)
    assert free.stage4.centre_holds == 0
    assert _centre_travel(held) < 0.05 < _centre_travel(loose), (
        _centre_travel(held), _centre_travel(loose))
    # a 'still' verdict relative to a frame stage IV did not see last is dropped with its rotation
    lost = dataclasses.replace(still[6].camera_delta, prev_stamp_ns=1)
    ev6 = OptimizerStage(CFG.optimizer)
    ev6.seen(still[5].stamp_ns, ())
    assert ev6.frame_evidence(measured_rotation(lost)) == ()


def test_a_bridged_gap_is_split_over_its_frames() -> None:
    """Frames 11 and 12 have no measurement; frame 13's is relative to frame 10 (stage I matched
    across the gap): stage IV gives each of frames 11-13 a third of it, so the committed camera
    follows the pan through the gap as closely as elsewhere."""
    from glamr_core.optimizer.evidence import RelativeRotation

    frames = _with_deltas(_frames(30, {"a": range(30), "b": range(5, 20)}))
    bridged = list(frames)
    for t in (11, 12):
        bridged[t] = dataclasses.replace(frames[t], camera_delta=None)
    three = STEP @ STEP @ STEP
    bridged[13] = dataclasses.replace(frames[13], camera_delta=CameraDelta(
        three, frames[10].stamp_ns, 100, 0.2))  # fmt: skip
    ev = camera_evidence_series(bridged, OptimizerStage(CFG.optimizer))
    for t in (11, 12, 13):
        (r,) = ev[t]
        assert isinstance(r, RelativeRotation) and r.prev_stamp_ns is None
        np.testing.assert_allclose(r.rotation, STEP, atol=1e-12)
    chain = StreamingChain(CFG)
    out = chain.run(bridged)
    assert chain.stage4.bridged == 1 and chain.stage4.camera_deltas == 29
    err = camera_rotation_errors([f.T_world_cam for f in out], _truth(30))
    assert err.max() < 0.02, err
    # unbridged (frames 11-13 without any measurement) the gap leaves a lasting error: with
    # the paper's E_2D only (the causal windows' offset / size terms off) more than 0.2 deg;
    # the defaults' offset / size terms (session 13) let the people carry the camera through
    # it better, but still not as well as the bridge
    gap = list(bridged)
    gap[13] = dataclasses.replace(frames[13], camera_delta=None)
    paper = dataclasses.replace(CFG, optimizer=dataclasses.replace(
        CFG.optimizer, causal=dataclasses.replace(CFG.optimizer.causal, lambda_2d_centre=0.0,
                                                  lambda_2d_size=0.0)))  # fmt: skip
    err_gap = camera_rotation_errors([f.T_world_cam for f in StreamingChain(paper).run(gap)],
                                     _truth(30))  # fmt: skip
    assert np.median(err_gap[14:]) > 0.2, err_gap
    err_def = camera_rotation_errors([f.T_world_cam for f in StreamingChain(CFG).run(gap)],
                                     _truth(30))  # fmt: skip
    assert np.median(err_def[14:]) < np.median(err_gap[14:])
    assert np.median(err_def[14:]) > 2 * err.max(), (err_def, err)
    # a gap measurement after a frame that had its own rotation is not a bridge: dropped
    ev2 = camera_evidence_series(
        [bridged[t] if t != 12 else frames[12] for t in range(30)], OptimizerStage(CFG.optimizer)
    )
    assert ev2[13] == ()
