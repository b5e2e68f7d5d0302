#!/usr/bin/env python3
"""Streaming stages II-IV before/after a change, in one run, on the product path: CPU ms per
frame per stage of the node configuration on the code of a base commit and on the working tree.

    .venv/bin/python scripts/speed_before_after.py --base COMMIT [--frames 300]
        [--obs-bag build/demo_run/outputs] [--out docs/results/speed_before_after]

Both sides run ``StreamingChain`` with the node graph's default configuration (``GlamrConfig()``
here; ``ChainConfig()`` on trees older than the unified configuration, which the nodes also
ran by default), torch on one thread, on the first ``--frames`` frames of every sequence of the
synthetic suite and on a recorded observation stream (``--obs-bag``, e.g. the outputs bag of
``glamr run bags/demo``). The base commit's ``glamr_core`` is exported with ``git archive`` into
build/speed_base/<commit> and run from there; base and new alternate per input. Each stage's
``step`` / ``flush`` is timed from outside with the thread's CPU time (the same wrapper on both
sides), so waiting for a core is not counted. The committed outputs of both are compared.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CHILD = r"""
import json, sys, time
import numpy as np, torch
torch.set_num_threads(1)
import os, glamr_core
if os.path.exists(os.path.join(os.path.dirname(glamr_core.__file__), "config.py")):
    from glamr_core.config import GlamrConfig as Cfg
else:  # a tree from before the unified configuration
    from glamr_core.stages import ChainConfig as Cfg
from glamr_core.stages import StreamingChain
src, what, n, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
if what == "bag":
    from glamr_core import bagio, msgconv
    with bagio.BagReader(src) as r:
        obs = [msgconv.msg_to_observations(r.deserialize(m))
               for m in r.messages(["/glamr/observations"])]
else:
    from glamr_core.synth.bags import read_sequence_bag
    obs = read_sequence_bag(src).observations
if n:
    obs = obs[:n]
chain = StreamingChain(Cfg())
cpu = {"stage2": 0.0, "stage3": 0.0, "stage4": 0.0}
def timed(stage, name):
    for meth in ("step", "flush"):
        f = getattr(stage, meth)
        def w(*a, f=f):
            c0 = time.thread_time()
            try:
                return f(*a)
            finally:
                cpu[name] += time.thread_time() - c0
        setattr(stage, meth, w)
timed(chain.stage2, "stage2"); timed(chain.stage3, "stage3"); timed(chain.stage4, "stage4")
c0 = time.thread_time()
res = chain.run(obs)
total = time.thread_time() - c0
np.savez(out, cams=np.stack([f.T_world_cam for f in res]),
         joints=np.concatenate([h.joints.ravel() for f in res for h in f.humans] or [np.zeros(0)]))
k = len(obs)
print(json.dumps({"frames": k, "people": sum(len(f.people) for f in obs) / max(k, 1),
                  "ms": {**{s: v * 1e3 / k for s, v in cpu.items()}, "total": total * 1e3 / k}}))
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="commit to compare against")
    ap.add_argument("--new", default=None,
                    help="commit to measure (default: the working tree; a commit is exported "
                    "like the base, so edits made while it runs do not leak in)")
    ap.add_argument("--frames", type=int, default=300, help="first N frames per input (0 = all)")
    ap.add_argument("--sequences", nargs="*", default=None, help="suite sequences (default all)")
    ap.add_argument("--obs-bag", type=Path, default=None, help="also this recorded stream")
    ap.add_argument("--out", type=Path, default=None, help="write OUT.md / OUT.json")
    a = ap.parse_args()
    def export(commit: str) -> tuple[str, Path]:
        sha = subprocess.check_output(["git", "rev-parse", "--short", commit], cwd=ROOT,
                                      text=True).strip()  # fmt: skip
        tree = ROOT / "build" / "speed_base" / sha
        if not (tree / "glamr_core").is_dir():
            tree.mkdir(parents=True, exist_ok=True)
            arc = subprocess.run(["git", "archive", sha, "glamr_core"], cwd=ROOT, check=True,
                                 capture_output=True).stdout  # fmt: skip
            subprocess.run(["tar", "-x", "-C", str(tree)], input=arc, check=True)
        return sha, tree

    sha, base = export(a.base)
    new_sha, new_tree = export(a.new) if a.new else ("working tree", ROOT)
    sys.path.insert(0, str(ROOT))
    from glamr_core.synth.suite import default_suite_dir, suite_specs

    suite = default_suite_dir()
    names = a.sequences or [s.name for s in suite_specs()]
    inputs = [(n, str(suite / n), "seq") for n in names]
    if a.obs_bag:
        inputs.append((f"recorded {a.obs_bag}", str(a.obs_bag.resolve()), "bag"))
    tmp = ROOT / "build" / "speed_base" / "out"
    tmp.mkdir(parents=True, exist_ok=True)
    rows = []
    import numpy as np

    for name, src, what in inputs:
        row: dict[str, object] = {"input": name}
        for label, tree in (("base", base), ("new", new_tree)):
            env = dict(os.environ, PYTHONPATH=str(tree))
            dump = tmp / f"{label}.npz"
            load = os.getloadavg()[0]
            p = subprocess.run([sys.executable, "-c", CHILD, src, what, str(a.frames), str(dump)],
                               env=env, cwd=tree, capture_output=True, text=True)  # fmt: skip
            if p.returncode:
                print(p.stderr, file=sys.stderr)
                raise SystemExit(f"{label} failed on {name}")
            row[label] = {**json.loads(p.stdout.strip().splitlines()[-1]), "load": load}
        b, n = np.load(tmp / "base.npz"), np.load(tmp / "new.npz")
        same = b["cams"].shape == n["cams"].shape and b["joints"].shape == n["joints"].shape
        row["max_diff_m"] = (float(max(np.abs(b["cams"] - n["cams"]).max(),
                                       np.abs(b["joints"] - n["joints"]).max(initial=0.0)))
                             if same else None)  # fmt: skip
        rows.append(row)
        bt, nt = row["base"]["ms"]["total"], row["new"]["ms"]["total"]  # type: ignore[index]
        print(f"{name}: base {bt:.1f} new {nt:.1f} CPU ms/frame (x{nt / bt:.2f}), "
              f"outputs differ by {row['max_diff_m']}", file=sys.stderr)  # fmt: skip
        report(a, rows, sha, new_sha)  # after every input: a stop keeps what was measured
    return 0


def report(a: argparse.Namespace, rows: list[dict[str, Any]], sha: str, new_sha: str) -> None:
    """Print and (with --out) write the table of the inputs measured so far."""
    head = ("| input | frames | people/frame | base II / III / IV | new II / III / IV | "
            "base total | new total | new / base | outputs max diff (m) |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        b_, n_ = r["base"], r["new"]  # type: ignore[assignment]
        bm, nm = b_["ms"], n_["ms"]  # type: ignore[index]
        lines.append(
            f"| {r['input']} | {n_['frames']} | {n_['people']:.1f} | "  # type: ignore[index]
            f"{bm['stage2']:.2f} / {bm['stage3']:.2f} / {bm['stage4']:.2f} | "
            f"{nm['stage2']:.2f} / {nm['stage3']:.2f} / {nm['stage4']:.2f} | {bm['total']:.2f} | "
            f"{nm['total']:.2f} | {nm['total'] / bm['total']:.2f} | {r['max_diff_m']} |"
        )
    tot_b = sum(r["base"]["ms"]["total"] * r["base"]["frames"] for r in rows)  # type: ignore[index]
    tot_n = sum(r["new"]["ms"]["total"] * r["new"]["frames"] for r in rows)  # type: ignore[index]
    table = "\n".join(lines)
    print(table)
    print(f"all inputs: new / base CPU = {tot_n / tot_b:.3f}")
    if a.out:
        cmd = "scripts/speed_before_after.py " + " ".join(sys.argv[1:])
        md = ["# Streaming stages II-IV, node configuration: base commit vs working tree", "",
              f"Command: `{cmd}` (base {sha}, new {new_sha}; "
              f"{platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} cores, load average per run in the .json)", "",
              "CPU ms per input frame (thread CPU time of each stage's step/flush, one torch "
              "thread), the first "
              f"{a.frames or 'all'} frames of each input.", "", table, "",
              f"All inputs together: new / base CPU = {tot_n / tot_b:.3f}.", ""]  # fmt: skip
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.with_suffix(".md").write_text("\n".join(md))
        a.out.with_suffix(".json").write_text(json.dumps({"command": cmd, "base": sha,
                                                          "new": new_sha, "rows": rows},
                                                         indent=1))  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
