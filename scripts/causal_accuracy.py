#!/usr/bin/env python3
"""Causal streaming pipeline (learned stage III) accuracy per suite sequence, for before/after
checks of a speed change on the same weights.

    PYTHONPATH=<code tree> .venv/bin/python scripts/causal_accuracy.py OUT.npz SEQ [SEQ ...]
        [--weights glamr_core/weights/traj_causal.pt]

Runs glamr_core.pipeline.StreamingPipeline (causal defaults L=10 W=45 S=5, linear stage II)
on each whole sequence of the synthetic suite with torch on one thread, prints G-MPJPE,
W-MPJPE-100, PA-MPJPE (visible), camera rotation error and CPU ms per frame as JSON, and saves
the committed cameras and joints to OUT.npz so that two code trees can be compared. Run it
from the code tree to test (cd build/speed_base/<commit>, PYTHONPATH=.) to score a base
commit exported by scripts/speed_before_after.py.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

import glamr_core
from glamr_core import evaluation as E
from glamr_core.config import GlamrConfig, apply_overrides
from glamr_core.stages import StreamingChain
from glamr_core.synth.bags import read_sequence_bag
from glamr_core.synth.suite import default_suite_dir

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("sequences", nargs="+")
    ap.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                    help="override the node configuration, as `glamr run --param`")
    ap.add_argument("--suite-dir", type=Path, default=None)
    a = ap.parse_args()
    torch.set_num_threads(1)
    suite = a.suite_dir or default_suite_dir()
    scores, dump = {}, {}
    for name in a.sequences:
        seq = read_sequence_bag(suite / name)
        cfg = apply_overrides(GlamrConfig(), a.param)
        c0 = time.process_time()
        res = StreamingChain(cfg).run(seq.observations)
        cpu = time.process_time() - c0
        sc = E.score_sequence(name, [res], seq.ground_truth, 30.0, None).total.to_dict()
        scores[name] = {k: sc.get(k) for k in ("g_mpjpe", "w_mpjpe", "pa_mpjpe_vis", "cam_rot")}
        scores[name]["cpu_ms_per_frame"] = cpu / len(res) * 1e3
        dump[name + "_cams"] = np.stack([f.T_world_cam for f in res])
        dump[name + "_joints"] = np.concatenate(
            [h.joints.ravel() for f in res for h in f.humans] or [np.zeros(0)]
        )
    np.savez(a.out, **dump)
    print(json.dumps({"code": glamr_core.__file__, "scores": scores}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
