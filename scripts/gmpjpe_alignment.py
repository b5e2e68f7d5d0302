"""Diagnosis (docs/results/robot_tf.md): G-MPJPE with TF against the same outputs scored
without its per-segment alignment.

The batch reference (node defaults, the trained weights of ``GLAMR_WEIGHTS``, default
/work/main/glamr_core/weights) with the exact camera as TF, the first 600 frames of each named
sequence of the synthetic suite v2: G-MPJPE, the joint error without alignment (odom = the true
world), observed vs infilled person-frames, the heading error.

Usage: python scripts/gmpjpe_alignment.py SEQ [SEQ ...]
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import torch

from glamr_core import evaluation as E
from glamr_core.bench.pipeline import _sequences, tf_evidence
from glamr_core.config import GlamrConfig, apply_overrides
from glamr_core.geometry import axis_angle_to_matrix
from glamr_core.odometry import OdometryDrift
from glamr_core.stages import run_batch


def _yaw(aa: np.ndarray) -> float:
    f = np.asarray(axis_angle_to_matrix(aa)) @ np.array([0.0, 0.0, 1.0])  # SMPL forward
    return float(np.arctan2(f[1], f[0]))


def main(names: list[str]) -> None:
    torch.set_num_threads(1)
    w = os.environ.get("GLAMR_WEIGHTS", "/work/main/glamr_core/weights")
    cfg = apply_overrides(GlamrConfig(), [
        f"infiller.weights:={w}/infiller.pt", f"traj_pred.weights:={w}/traj_causal.pt",
        f"traj_pred.batch_weights:={w}/trajectory.pt"])  # fmt: skip
    seqs = _sequences(argparse.Namespace(suite="glamr-synth-v2", suite_dir=None), names, 600)
    for name, seq in seqs:
        ev = tf_evidence(seq, OdometryDrift(0.0, 0.0))
        fr = run_batch(seq.observations, cfg, camera_evidence=ev).frames
        g = E.score_sequence(name, [fr], seq.ground_truth, 30.0, None).total.values["g_mpjpe"]
        gt = {f.stamp_ns: {h.track_id: h for h in f.humans} for f in seq.ground_truth}
        rows: dict[bool, list[float]] = {True: [], False: []}
        he = []
        for f in fr:
            for h in f.humans:
                t = gt[f.stamp_ns].get(h.track_id.split("#")[0])
                if t is None:
                    continue
                rows[h.observed].append(float(np.linalg.norm(h.joints - t.joints, axis=1).mean()))
                d = _yaw(h.root_orient) - _yaw(t.root_orient)
                he.append(abs(np.degrees(np.arctan2(np.sin(d), np.cos(d)))))
        a = np.array(rows[True] + rows[False]) * 1e3
        inf = np.mean(rows[False]) * 1e3 if rows[False] else float("nan")
        print(f"{name} batch exact TF: G-MPJPE {g:.0f} mm; no alignment: MPJPE mean {a.mean():.0f}"
              f" median {np.median(a):.0f} p90 {np.percentile(a, 90):.0f} mm; observed "
              f"{len(rows[True])} person-frames mean {np.mean(rows[True]) * 1e3:.0f} mm, infilled "
              f"{len(rows[False])} mean {inf:.0f} mm; heading error median {np.median(he):.1f} "
              f"p90 {np.percentile(he, 90):.1f} deg", flush=True)  # fmt: skip


if __name__ == "__main__":
    main(sys.argv[1:])
