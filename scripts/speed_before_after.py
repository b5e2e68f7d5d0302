#!/usr/bin/env python3
"""Streaming stages II-IV before/after a change, in one run: frames per CPU second and wall
frames/s of the same input on the code of a base commit and on the working tree, alternating.

    .venv/bin/python scripts/speed_before_after.py --base COMMIT [--frames 300] [--reps 3]
        [--base-env OPENBLAS_NUM_THREADS=1] [--out docs/results/speed_before_after]

The base commit is exported with ``git archive`` into build/speed_base/<commit> and run from
there (its own glamr_core); both run StreamingPipeline (learned stage III, the causal config's
defaults) on a looped suite sequence with torch on one thread, and dump the committed outputs so
that the largest difference between the two is reported too. On a shared machine the CPU time
of the process is the cost on one core; the wall rate includes waiting for a core.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHILD = r"""
import json, sys, time
import numpy as np, torch
from glamr_core.bench.pipeline import _looped
from glamr_core.optimizer import CausalConfig
from glamr_core.pipeline import PipelineConfig, StreamingPipeline
from glamr_core.synth.bags import read_sequence_bag
torch.set_num_threads(1)
suite, name, n, weights, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4], sys.argv[5]
obs = _looped(read_sequence_bag(__import__("pathlib").Path(suite) / name).observations, n)
cfg = PipelineConfig(causal=CausalConfig(), trajectory="learned", trajectory_weights=weights)
p = StreamingPipeline(cfg)
res = []
t0, c0 = time.perf_counter(), time.process_time()
for f in obs:
    res.extend(p.step(f))
res.extend(p.finish())
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
np.savez(out, cams=np.stack([f.T_world_cam for f in res]),
         joints=np.concatenate([h.joints.ravel() for f in res for h in f.humans]))
print(json.dumps({"fps_wall": n / wall, "fps_cpu": n / cpu}))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="commit to compare against")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--sequences", nargs="+", default=["pan_1p", "pan_4p"])
    ap.add_argument("--weights", default=str(ROOT / "glamr_core" / "weights" / "traj_causal.pt"))
    ap.add_argument("--base-env", nargs="*", default=[], help="VAR=VALUE for the base runs")
    ap.add_argument("--out", type=Path, default=None, help="write OUT.md / OUT.json")
    a = ap.parse_args()
    sha = subprocess.check_output(["git", "rev-parse", "--short", a.base], cwd=ROOT, text=True)
    sha = sha.strip()
    base = ROOT / "build" / "speed_base" / sha
    if not (base / "glamr_core").is_dir():
        base.mkdir(parents=True, exist_ok=True)
        arc = subprocess.run(["git", "archive", sha, "glamr_core"], cwd=ROOT, check=True,
                             capture_output=True).stdout  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(base)], input=arc, check=True)
    sys.path.insert(0, str(ROOT))
    from glamr_core.synth.suite import default_suite_dir

    suite = str(default_suite_dir())
    benv = dict(os.environ, **dict(kv.split("=", 1) for kv in a.base_env))
    tmp = ROOT / "build" / "speed_base" / "out"
    tmp.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in a.sequences:
        for rep in range(a.reps):
            for label, tree, env in (("base", base, benv), ("new", ROOT, dict(os.environ))):
                env = dict(env, PYTHONPATH=str(tree))
                dump = tmp / f"{label}_{name}.npz"
                load = os.getloadavg()[0]
                r = subprocess.run([sys.executable, "-c", CHILD, suite, name, str(a.frames),
                                    a.weights, str(dump)], cwd=tree, env=env, check=True,
                                   capture_output=True, text=True)  # fmt: skip
                res = json.loads(r.stdout.strip().splitlines()[-1])
                rows.append({"sequence": name, "rep": rep, "code": label, "load_1min": load, **res})
                print(rows[-1], file=sys.stderr)
    import numpy as np

    diffs = {}
    for name in a.sequences:
        x, y = np.load(tmp / f"base_{name}.npz"), np.load(tmp / f"new_{name}.npz")
        diffs[name] = {k: float(np.abs(x[k] - y[k]).max()) for k in x.files}
    extra = f" --base-env {' '.join(a.base_env)}" if a.base_env else ""
    cmd = (f".venv/bin/python scripts/speed_before_after.py --base {a.base} --frames {a.frames} "
           f"--reps {a.reps}{extra}")  # fmt: skip
    lines = [
        "# Streaming stages II-IV before / after",
        "",
        f"Command: `{cmd}`  ",
        f"Base {sha} vs the working tree, alternating runs; {a.frames} frames of each looped "
        "sequence, learned causal stage III, torch on one thread, 2 shared cores.",
        "",
        "| sequence | code | rep | frames per CPU s | frames/s wall | load (1 min) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['sequence']} | {r['code']} | {r['rep']} | {r['fps_cpu']:.1f} | "
                     f"{r['fps_wall']:.1f} | {r['load_1min']:.1f} |")  # fmt: skip
    lines += ["", "Largest difference of the committed outputs, base vs new (m):", ""]
    for name, d in diffs.items():
        lines.append(f"- {name}: " + ", ".join(f"{k} {v:.2g}" for k, v in d.items()))
    md = "\n".join(lines) + "\n"
    print(md)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.with_suffix(".md").write_text(md)
        a.out.with_suffix(".json").write_text(json.dumps({"rows": rows, "max_diff": diffs},
                                                         indent=1))  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
