"""``python -m glamr_core.bench.heldout``: generalisation to held-out kinds, measured.

Runs ``glamr bench-pipeline`` (node defaults, the product's code: StreamingChain / run_batch)
for {product weights, variant weights} x {suite v2, the held-out suite} and writes one table:
per sequence and overall, G-MPJPE of the camera-frame + linear baseline, batch and causal, with
batch / baseline and causal / batch. The variant weights are nets trained with
``glamr train --split-scheme kinds`` (glamr_core.corpus.HELD_OUT_KINDS removed from training);
on ``glamr-synth-heldout-v1`` they are a held-out measurement. The product weights saw those
kinds in training (the fixed split holds out takes, not kinds), so on the held-out suite they
are not. Each cell is one bench-pipeline run with its own report under ``--cells``; a cell
whose report exists with the same command is reused (``--rerun`` forces it).
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from glamr_core.bench.report import write_report
from glamr_core.paths import repo_root
from glamr_core.synth.suite import HELDOUT_SUITE

SUITES = ("glamr-synth-v2", HELDOUT_SUITE)
METHODS = ("camera-frame + linear", "batch (learned", "causal L=")


def cell_args(weights: Path | None, suite: str, frames: int, only: list[str], out: Path
              ) -> list[str]:  # fmt: skip
    """The bench-pipeline arguments of one cell."""
    a = ["--suite", suite, "--frames", str(frames), "--methods", *METHODS, "--out", str(out)]
    if only:
        a[4:4] = ["--only", *only]
    return a + (["--weights-dir", str(weights)] if weights is not None else [])


def run_cell(args: list[str], out: Path, rerun: bool) -> dict[str, Any]:
    """One bench-pipeline run (reused when ``out``.json holds the same command)."""
    command = "glamr bench-pipeline " + " ".join(args)
    js = out.with_suffix(".json")
    if js.is_file() and not rerun:
        old = json.loads(js.read_text())
        if old.get("header", {}).get("command") == command:
            print(f"reusing {js}", file=sys.stderr)
            return dict(old)
    print(f"running {command}", file=sys.stderr)
    glamr = Path(sys.executable).with_name("glamr")
    exe = [str(glamr)] if glamr.is_file() else [shutil.which("glamr") or "glamr"]
    subprocess.run([*exe, "bench-pipeline", *args], check=True)
    return dict(json.loads(js.read_text()))


def _row(rep: dict[str, Any], prefix: str) -> dict[str, Any]:
    rows: list[dict[str, Any]] = rep["accuracy"]["rows"]
    return next(r for r in rows if r["method"].startswith(prefix))


def summarise(rep: dict[str, Any]) -> list[dict[str, Any]]:
    """Per sequence and overall: G-MPJPE baseline / batch / causal and the two ratios."""
    base, bat, cau = (_row(rep, m) for m in METHODS)
    out = []
    for name in [*rep["accuracy"]["sequences"], "overall"]:
        g = [(r if name == "overall" else r["per_sequence"][name])["g_mpjpe"]
             for r in (base, bat, cau)]  # fmt: skip
        out.append({"sequence": name, "baseline": g[0], "batch": g[1], "causal": g[2],
                    "batch_over_baseline": g[1] / g[0], "causal_over_batch": g[2] / g[1]})
    return out


def held_out_share(suite: str, names: list[str]) -> dict[str, float]:
    """Per sequence of ``suite``: the share of the clips its people play that belong to a
    held-out kind (glamr_core.corpus.HELD_OUT_KINDS; over the whole sequence, by clip count)."""
    from glamr_core.corpus import HELD_OUT_KINDS, clip_tags
    from glamr_core.synth.bags import read_sequence_bag
    from glamr_core.synth.suite import default_suite_dir

    out = {}
    for n in names:
        info = read_sequence_bag(default_suite_dir(suite) / n).info
        clips = [c for p in info["people"] for c in p["clips"]]
        out[n] = sum(HELD_OUT_KINDS.holds_out(clip_tags(c)) for c in clips) / max(len(clips), 1)
    return out


def table(cells: list[dict[str, Any]]) -> str:
    lines = ["| weights | suite | sequence | held-out clips | baseline G-MPJPE | batch | causal "
             "| batch / baseline | causal / batch |", "|---|---|---|---|---|---|---|---|---|"]
    for c in cells:
        for r in c["summary"]:
            seq = f"**{r['sequence']}**" if r["sequence"] == "overall" else r["sequence"]
            share = c.get("held_out_share", {}).get(r["sequence"])
            sh = "" if share is None else f"{share:.0%}"
            lines.append(f"| {c['weights']} | {c['suite']} | {seq} | {sh} | {r['baseline']:.0f} | "
                         f"{r['batch']:.0f} | {r['causal']:.0f} | "
                         f"{r['batch_over_baseline']:.2f}x | {r['causal_over_batch']:.2f}x |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m glamr_core.bench.heldout", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--variant-weights", type=Path, required=True,
                   help="folder of the held-out-kinds nets (infiller.pt, trajectory.pt, "
                   "traj_causal.pt)")
    p.add_argument("--frames", type=int, default=600, help="first N frames per sequence")
    p.add_argument("--only", nargs="+", default=[], help="sequences (default: bench-pipeline's)")
    p.add_argument("--cells", type=Path, default=Path("build/heldout/bench"),
                   help="where each cell's bench-pipeline report goes (relative: to the "
                   "current folder)")
    p.add_argument("--rerun", action="store_true", help="rerun cells whose report exists")
    p.add_argument("--out", type=Path,
                   default=repo_root() / "docs" / "results" / "bench_pipeline_heldout")
    args = p.parse_args(argv)
    cells = []
    for label, w in (("product", None), ("held-out variant", args.variant_weights)):
        for suite in SUITES:
            out = args.cells / f"{label.split()[-1]}_{suite}"
            rep = run_cell(cell_args(w, suite, args.frames, args.only, out), out, args.rerun)
            cells.append({"weights": label, "suite": suite, "cell": str(out),
                          "command": rep["header"]["command"], "weight_files": rep["weights"],
                          "load_average_at_start": rep["load_average_at_start"],
                          "summary": summarise(rep),
                          "held_out_share": held_out_share(suite, rep["accuracy"]["sequences"])
                          })  # fmt: skip
    t = table(cells)
    print(t)
    w = "; ".join(f"{c['weights']}: " + ", ".join(f"{k} {v['sha256'][:12]}" for k, v in
                  c["weight_files"].items()) for c in cells[::2])  # fmt: skip
    body = "\n".join([
        "G-MPJPE in mm, node defaults (glamr_core.config.GlamrConfig), batch = run_batch, "
        "causal = StreamingChain, baseline = camera-frame + linear. Weight sha256 (first 12): "
        f"{w}. The product weights saw the held-out kinds in training, so their rows on "
        f"`{HELDOUT_SUITE}` are not a held-out measurement; the variant's are "
        "(docs/corpus.md, docs/synthetic_benchmark.md). 'held-out clips': the share of the "
        "clips the sequence's people play that are of a held-out kind (whole sequence, by "
        "clip count): the variant nets never trained on those.", "",
        "Cells (each a `glamr bench-pipeline` report): " + "; ".join(
            f"`{c['command']}` (load {c['load_average_at_start'][0]:.0f})" for c in cells), "",
        t, ""])  # fmt: skip
    command = "python -m glamr_core.bench.heldout " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))  # fmt: skip
    write_report(args.out, "Held-out kinds: product vs held-out variant nets (bench-pipeline)",
                 body, {"cells": cells}, command=command)  # fmt: skip
    print(f"wrote {args.out}.md / .json", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
