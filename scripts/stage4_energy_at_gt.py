"""Issue-5 diagnosis: stage IV energy per term at the batch solution, at its initialisation and
at the ground-truth state of a synthetic-suite sequence, then LM started from the ground truth.

If the ground-truth basin (LM started at the ground truth) ends lower than the solution, the
batch result is an optimisation / initialisation problem; if it ends at the same energy far from
the ground truth, the energy itself (stage III's prior on an unobservable direction) decides.

    .venv/bin/python scripts/stage4_energy_at_gt.py WEIGHTS SEQUENCE [options]

WEIGHTS = batch stage III net (or "oracle" for the ground-truth egocentric trajectory);
--vo SIGMA_DEG adds a simulated camera rotation measurement from the ground-truth camera (E_vo),
--rotation-only sets camera_motion="rotation_only", --iters the batch / from-GT LM iterations.
The ground truth is mapped into the solver's gauge (the first person's start xy / heading).
"""

from __future__ import annotations

import argparse
import copy
from dataclasses import replace
from typing import Any

import numpy as np
import torch

import glamr_core.geometry as geo
from glamr_core import evaluation
from glamr_core.bench.pipeline import OracleTrajectorySource
from glamr_core.config import GlamrConfig, InfillerStageConfig, TrajectoryStageConfig
from glamr_core.optimizer import batch
from glamr_core.optimizer.energy import build_blocks, window_energy
from glamr_core.optimizer.init import pose
from glamr_core.optimizer.problem import Window, empty_window
from glamr_core.optimizer.solver import solve_window
from glamr_core.stages import run_batch
from glamr_core.synth.bags import read_sequence_bag
from glamr_core.synth.suite import SUITE_VERSION, SUITE_VERSIONS, default_suite_dir
from glamr_core.types import CameraDelta


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("weights")
    ap.add_argument("sequence")
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--vo", type=float, default=None, metavar="SIGMA_DEG")
    ap.add_argument("--rotation-only", action="store_true")
    ap.add_argument("--iters", type=int, default=200)
    ap.add_argument("--suite", choices=SUITE_VERSIONS, default=SUITE_VERSION)
    a = ap.parse_args()
    torch.set_num_threads(1)
    s = read_sequence_bag(default_suite_dir(a.suite) / a.sequence)
    obs, gt = copy.deepcopy(s.observations[: a.frames]), s.ground_truth[: a.frames]
    if a.vo is not None:
        rng = np.random.default_rng(0)
        for t in range(1, len(obs)):
            d = gt[t - 1].T_world_cam[:3, :3].T @ gt[t].T_world_cam[:3, :3]
            noise = geo.axis_angle_to_matrix(np.radians(a.vo) * rng.standard_normal(3))
            obs[t].camera_delta = CameraDelta(rotation=d @ noise, prev_stamp_ns=obs[t - 1].stamp_ns,
                                              inliers=200, rms_px=0.5)  # fmt: skip
    oracle = a.weights == "oracle"
    cfg = GlamrConfig(infiller=InfillerStageConfig(method="linear"),
                      traj_pred=TrajectoryStageConfig(batch_weights="" if oracle else a.weights))
    oc = cfg.optimizer
    oc = replace(oc, batch_solver=replace(oc.batch_solver, max_iters=a.iters))
    if a.rotation_only:
        oc = replace(oc, camera_dof="rotation_only")
    cfg = replace(cfg, optimizer=oc)
    cap: dict[str, Any] = {}
    orig = batch.solve_batch

    def spy(seq: batch.SequenceInput, *args: Any) -> batch.BatchSolution:
        cap["seq"] = seq
        cap["sol"] = sol = orig(seq, *args)
        return sol

    batch.solve_batch = spy  # type: ignore[assignment]
    src = OracleTrajectorySource(gt) if oracle else None
    fr = run_batch(obs, cfg, src).frames
    seq: batch.SequenceInput = cap["seq"]
    sol: batch.BatchSolution = cap["sol"]
    weights = cfg.optimizer.weights
    g_mpjpe = evaluation.score_sequence(a.sequence, [fr], gt, 30.0, None).total.to_dict()["g_mpjpe"]
    st = sol.stats
    assert st is not None
    print(
        f"{a.sequence} G-MPJPE {g_mpjpe:.0f} mm; LM {st.iterations} iterations "
        f"({st.accepted} accepted), energy {st.energy_init:.4g} -> {st.energy_final:.4g}"
    )

    def window_at(cam_T: np.ndarray, roots: list[tuple[int, np.ndarray, np.ndarray]]) -> Window:
        w = empty_window(len(seq.persons), seq.num_frames, seq.persons[0].points_local.shape[1])
        batch.fill_window(w, seq.persons, 0, seq.intrinsics, weights)
        w.cam_R = torch.from_numpy(cam_T[:, :3, :3].copy())
        w.cam_t = torch.from_numpy(cam_T[:, :3, 3].copy())
        for i, (start, R, p) in enumerate(roots):
            sl = slice(start, start + len(p))
            w.root_R[i, sl], w.root_p[i, sl] = torch.from_numpy(R), torch.from_numpy(p)
            w.prior_R[i, sl] = torch.from_numpy(sol.priors[i].root_R)
            w.prior_p[i, sl] = torch.from_numpy(sol.priors[i].root_p)
        w.gauge[int(np.argmin([p.start for p in seq.persons]))] = True
        w.camera_evidence = [seq.evidence(t) for t in range(seq.num_frames)]
        return w

    def report(tag: str, w: Window) -> None:
        e, terms = window_energy(build_blocks(w, weights), w)
        print(f"{tag:9s} E {e:.4g}  " + " ".join(f"{k} {v:.3g}" for k, v in terms.items() if v))

    report("solution", window_at(sol.T_world_cam, [(p.start, p.root_R, p.root_p)
                                                   for p in sol.persons]))  # fmt: skip
    init = batch.initialise(seq, weights.lambda_vo > 0)
    report(
        "init", window_at(init.T_world_cam, [(p.start, p.root_R, p.root_p) for p in init.persons])
    )

    def gt_root(tid: str, start: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        hs = [next(h for h in gt[t].humans if h.track_id == tid.split("#")[0])
              for t in range(start, start + n)]  # fmt: skip
        R = geo.axis_angle_to_matrix(np.stack([h.root_orient for h in hs]))
        return np.asarray(R), np.stack([h.root_position for h in hs])

    gi = int(np.argmin([p.start for p in seq.persons]))
    Rg0, pg0 = gt_root(seq.persons[gi].track_id, seq.persons[gi].start, 1)
    pr = sol.priors[gi]
    Rz = np.asarray(
        geo.rotation_z(np.asarray(float(geo.heading(pr.root_R[0]) - geo.heading(Rg0[0]))))
    )
    off = pr.root_p[0] - Rz @ pg0[0]
    off[2] = 0.0
    roots = []
    for p in seq.persons:
        R, pp = gt_root(p.track_id, p.start, p.n)
        roots.append((p.start, Rz @ R, pp @ Rz.T + off))
    w_gt = window_at(pose(Rz, off) @ np.stack([g.T_world_cam for g in gt]), roots)
    report("GT", w_gt)
    st_gt = solve_window(w_gt, weights, cfg.batch_solver)
    report("LM@GT", w_gt)
    print(
        f"LM@GT: {st_gt.iterations} iterations, {st_gt.energy_init:.4g} -> {st_gt.energy_final:.4g}"
    )
    for i, (start, _, pp) in enumerate(roots):
        d_gt = np.linalg.norm(w_gt.root_p[i, start : start + len(pp)].numpy() - pp, axis=1)
        d_sol = np.linalg.norm(sol.persons[i].root_p - pp, axis=1)
        print(f"person {i}: mean root error (gauge frame) LM@GT {d_gt.mean():.3f} m, "
              f"solution {d_sol.mean():.3f} m")  # fmt: skip


if __name__ == "__main__":
    main()
