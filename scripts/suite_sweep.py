"""Batch / causal G-MPJPE (learned stage III, node defaults + overrides) on synthetic-suite
sequences, without the benchmark's other rows: a quick weight check (docs/optimizer.md, session 11).

    python scripts/suite_sweep.py --frames 600 [--param optimizer.weights.lambda_2d:=10.0] [--tf]

``--tf``: batch and causal get the true camera as a robot's TF with odometry drift (as
``glamr bench-pipeline --tf``: 1 % scale error, 3 deg/min yaw drift by default), outputs in odom.
"""

from __future__ import annotations

import argparse
import json
from types import SimpleNamespace

from glamr_core import evaluation as E
from glamr_core.bench import pipeline as BP
from glamr_core.config import GlamrConfig, apply_overrides
from glamr_core.odometry import add_tf_arguments, tf_drift
from glamr_core.stages import StreamingChain, run_batch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="glamr-synth-v2")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--only", nargs="+", default=["pan_1p", "pan_2p", "walk_1p", "walk_2p",
                                                  "orbit_1p"])  # fmt: skip
    ap.add_argument("--param", action="append", default=[])
    ap.add_argument("--which", default="batch,causal", help="of baseline,batch,causal")
    ap.add_argument("--metrics", nargs="*", default=["w_mpjpe", "wa_mpjpe", "pa_mpjpe_vis", "rte"],
                    help="suite-mean metrics printed beside G-MPJPE")
    ap.add_argument("--image-rotation", type=float, default=None, metavar="DEG",
                    help="give batch and causal what stage I measures on real images: the true "
                    "camera rotation per frame, DEG of noise (bench.pipeline.with_image_rotation; "
                    "the baseline ignores it)")  # fmt: skip
    ap.add_argument("--stage1-flips", type=float, nargs=2, default=None,
                    metavar=("RATE_HZ", "MEAN_S"),
                    help="add stage I's front / back confusion as real footage shows it: 2D "
                    "sides swapped, body reflected in depth (bench.pipeline.with_stage1_flips): "
                    "flips start at RATE_HZ per second while a person faces away from the "
                    "camera (a tenth of it while facing it) and last MEAN_S seconds on average "
                    "(the demo bag: 0.5 2)")  # fmt: skip
    add_tf_arguments(ap)
    a = ap.parse_args()
    drift = tf_drift(a)
    cfg = apply_overrides(GlamrConfig(), a.param) if a.param else GlamrConfig()
    seqs = BP._sequences(SimpleNamespace(suite=a.suite, suite_dir=None), a.only, a.frames)
    if a.image_rotation is not None:
        seqs = [(n, BP.with_image_rotation(s, a.image_rotation)) for n, s in seqs]
    if a.stage1_flips is not None:
        rate, mean_s = a.stage1_flips
        seqs = [(n_, BP.with_stage1_flips(s, rate, mean_s)) for n_, s in seqs]
    evidence = {name: BP.tf_evidence(s, drift) for name, s in seqs} if drift else {}
    res = {}
    for label in a.which.split(","):
        sc = []
        for name, s in seqs:
            ev = evidence.get(name)
            if label == "batch":
                fr = run_batch(s.observations, cfg, camera_evidence=ev).frames
            elif label == "baseline":
                fr = BP.baseline_linear(s)
            else:
                fr = StreamingChain(cfg, camera_evidence=ev).run(s.observations)
            sc.append(E.score_sequence(name, [fr], s.ground_truth, 30.0, None))
        agg = E.aggregate_suite(sc).to_dict()
        res[label] = {"all": agg["g_mpjpe"],
                      **{x.name: round(x.total.to_dict()["g_mpjpe"], 1) for x in sc},
                      **{f"all_{k}": agg.get(k) for k in a.metrics}}  # fmt: skip
    print(json.dumps({"param": a.param, "suite": a.suite, "frames": a.frames,
                      "tf": None if drift is None else [drift.scale_error,
                                                        drift.yaw_drift_deg_per_min],
                      "image_rotation_deg": a.image_rotation, "stage1_flips": a.stage1_flips,
                      **res}))  # fmt: skip


if __name__ == "__main__":
    main()
