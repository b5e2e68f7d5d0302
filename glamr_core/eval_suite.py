"""``glamr eval-suite``: regenerate the benchmark suite if needed, run a method, score it all.

One command from a clean checkout (``glamr eval-suite --method baseline``):

1. builds the motion corpus and the suite's sequence bags when they are missing
   (glamr_core.synth.suite; ``--regenerate`` forces it);
2. runs the method on every sequence's observations and writes its result bags
   (/humans/global_poses + /glamr/camera_pose) to ``<suite>/results/<method>/<sequence>``;
3. scores each result bag against its sequence bag exactly as ``glamr eval`` does and prints one
   table (a row per sequence plus the suite aggregate); ``--out PREFIX`` writes PREFIX.json and
   PREFIX.md (default ``docs/results/synth_<method>``) with the command and suite version.

Methods: ``baseline`` (camera-frame estimates + linear interpolation, glamr_core.baselines),
``baseline-last`` (camera-frame + last pose held), ``bags`` (score existing result bags named
``<results-dir>/<sequence>``, e.g. from ``glamr run``; several folders are samples), or
``py:MODULE:FUNCTION`` for any in-process method
``FUNCTION(seq: glamr_core.synth.bags.SequenceBag) -> list[FrameWorldPoses]``.

``--sequence BAG [BAG ...]`` scores sequence bags outside the fixed suite instead (any bag with
/glamr/observations and /gt/humans, e.g. from ``glamr make-synth --bvh``): nothing is built,
each is named by its folder, and its results go to ``<its folder's parent>/results/<method>/``
(method ``bags``: ``--results-dir`` holds ``<name>``).
"""

from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

from glamr_core import evaluation as E
from glamr_core.baselines import camera_frame_baseline
from glamr_core.bench.report import out_prefix, write_report
from glamr_core.errors import ConfigError
from glamr_core.paths import repo_root
from glamr_core.synth.bags import (
    SequenceBag,
    read_result_bag,
    read_sequence_bag,
    write_result_bag,
)
from glamr_core.synth.bodyfns import joints_fn, vertices_fn
from glamr_core.synth.suite import SUITE_VERSION, build_suite, default_suite_dir, suite_specs
from glamr_core.types import INTERNAL_FPS, FrameWorldPoses

Method = Callable[[SequenceBag], list[FrameWorldPoses]]


def baseline_linear(seq: SequenceBag) -> list[FrameWorldPoses]:
    """Camera-frame + linear interpolation, camera fixed at the first GT pose."""
    return camera_frame_baseline(seq.observations, seq.ground_truth[0].T_world_cam, joints_fn(),
                                 "linear")  # fmt: skip


def baseline_last(seq: SequenceBag) -> list[FrameWorldPoses]:
    """Camera-frame + last pose held, camera fixed at the first GT pose."""
    return camera_frame_baseline(seq.observations, seq.ground_truth[0].T_world_cam, joints_fn(),
                                 "last")  # fmt: skip


METHODS: dict[str, Method] = {"baseline": baseline_linear, "baseline-last": baseline_last}


def resolve_method(name: str) -> Method | None:
    """A method by name (None for ``bags``). ``py:module:function`` imports it."""
    if name == "bags":
        return None
    if name in METHODS:
        return METHODS[name]
    if name.startswith("py:"):
        try:
            _p, mod, fn = name.split(":")
            func: Method = getattr(importlib.import_module(mod), fn)
        except (ValueError, ImportError, AttributeError) as err:
            raise ConfigError(f"cannot load method {name!r} (py:MODULE:FUNCTION): {err}") from err
        return func
    raise ConfigError(f"unknown method {name!r}; use one of {[*METHODS, 'bags', 'py:MOD:FN']}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--method", default="baseline",
                        help="baseline, baseline-last, bags or py:MODULE:FUNCTION")  # fmt: skip
    parser.add_argument("--suite-dir", type=Path, default=None,
                        help="suite folder (default data_cache/synth/<version>)")  # fmt: skip
    parser.add_argument("--results-dir", type=Path, nargs="+", default=None,
                        help="method 'bags': folder(s) of result bags named by sequence; "
                        "several folders = samples (best-of-k PA-MPJPE inv)")  # fmt: skip
    parser.add_argument("--regenerate", action="store_true", help="rebuild the suite's bags")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME")
    parser.add_argument("--sequence", nargs="+", type=Path, default=None, metavar="BAG",
                        help="score these sequence bags instead of the suite's")  # fmt: skip
    parser.add_argument("--out", type=Path, default=None,
                        help="write OUT.json, OUT.md (default docs/results/synth_M)")  # fmt: skip
    parser.add_argument("--no-write", action="store_true", help="print only")
    parser.add_argument("--no-pve", action="store_true", help="skip G-PVE")


def run(args: argparse.Namespace) -> int:
    method = resolve_method(args.method)
    if method is None and args.results_dir is None:
        raise ConfigError("method 'bags' needs --results-dir with one result bag per sequence")
    safe = args.method.replace(":", "_").replace("/", "_")
    items: list[tuple[str, Path, list[Path]]] = []  # name, sequence bag, result folders
    if args.sequence:
        for bag in args.sequence:
            if not bag.is_dir():
                raise ConfigError(f"sequence bag {bag} not found")
            res = list(args.results_dir or [bag.resolve().parent / "results" / safe])
            items.append((bag.resolve().name, bag, res))
        if len({n for n, _, _ in items}) != len(items):
            raise ConfigError("--sequence bags must have distinct folder names")
    else:
        suite_dir = args.suite_dir or default_suite_dir()
        specs = suite_specs()
        if args.only:
            specs = [s for s in specs if s.name in set(args.only)]
            if not specs:
                raise ConfigError(f"none of {args.only} is in the suite")
        print(f"suite {SUITE_VERSION} in {suite_dir}", file=sys.stderr)
        build_suite(suite_dir, specs, force=args.regenerate,
                    log=lambda s: print(s, file=sys.stderr))  # fmt: skip
        res = list(args.results_dir or [suite_dir / "results" / safe])
        items = [(s.name, suite_dir / s.name, res) for s in specs]
    vf = None if args.no_pve else vertices_fn()
    scores = []
    timings = {}
    for name, gt_bag, res_dirs in items:
        res_bag = res_dirs[0] / name
        seq = read_sequence_bag(gt_bag)
        if method is not None:
            t0 = time.perf_counter()
            frames = method(seq)
            timings[name] = 1000.0 * (time.perf_counter() - t0) / max(len(frames), 1)
            if res_bag.exists():
                shutil.rmtree(res_bag)
            res_bag.parent.mkdir(parents=True, exist_ok=True)
            write_result_bag(frames, res_bag)
        runs = [read_result_bag(d / name) for d in res_dirs]
        fps = float(seq.info.get("fps", INTERNAL_FPS))
        sc = E.score_sequence(name, runs, seq.ground_truth, fps, vf)
        if name in timings:
            sc.total.values["ms_per_frame"] = timings[name]
        scores.append(sc)
        print(f"  scored {name}", file=sys.stderr)
    suite = E.aggregate_suite(scores)
    rows = [(s.name, s.total) for s in scores] + [("**all**", suite)]
    print(E.table_text(rows))
    if not args.no_write:
        prefix = out_prefix(args.out or repo_root() / "docs" / "results" / f"synth_{safe}")
        report = E.scores_to_json(scores, suite)
        cmd = "glamr eval-suite --method " + args.method
        if args.sequence:
            cmd += " --sequence " + " ".join(str(b) for b in args.sequence)
        elif args.only:
            cmd += " --only " + " ".join(args.only)
        report.update({"suite_version": SUITE_VERSION, "method": args.method,
                       "ms_per_frame": timings})  # fmt: skip
        what = "Sequence bags" if args.sequence else f"Suite `{SUITE_VERSION}`"
        md = f"{what} ({len(scores)} sequences).\n\n" + E.table_markdown(rows)
        title = f"Synthetic benchmark: method `{args.method}`"
        m, j = write_report(prefix, title, md, report, command=cmd, config=args)
        print(f"wrote {j} and {m}", file=sys.stderr)
    return 0
