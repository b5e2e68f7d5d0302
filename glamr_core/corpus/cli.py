"""``glamr make-corpus``: build the cached corpus (:func:`glamr_core.corpus.build_corpus`)
and, with ``--report``, measure the retargeting error on every file."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from glamr_core.corpus.dataset import (
    ARCHIVE_RELATIVE,
    SPLITS,
    build_corpus,
    cache_dir,
    corpus_dir,
    default_rest_joints,
)
from glamr_core.corpus.retargeting import measure_retargeting


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cache-dir", type=Path, default=None,
        help="cache root (default $GLAMR_CACHE_DIR or <repo>/data_cache)",
    )  # fmt: skip
    parser.add_argument(
        "--archive", type=Path, default=None,
        help=f"the BVH archive (default <shared data>/{ARCHIVE_RELATIVE})",
    )  # fmt: skip
    parser.add_argument("--force", action="store_true", help="rebuild even if up to date")
    parser.add_argument("--limit", type=int, default=None, help="only the first N files")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--report", type=Path, default=None, metavar="PREFIX",
        help="also measure the retargeting error on every file and write PREFIX.md and "
        "PREFIX.json (e.g. docs/results/corpus)",
    )  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import torch

    # The rotation conversions run through torch on small tensors: its thread pool only
    # costs here (5x slower with 2 threads on a busy 2-core machine).
    torch.set_num_threads(1)
    meta = build_corpus(
        args.cache_dir,
        archive=args.archive,
        force=args.force,
        limit=args.limit,
        progress=not args.no_progress,
    )
    state = "built" if meta["rebuilt"] else "up to date"
    print(f"motion corpus {state}: {corpus_dir(args.cache_dir)} ({meta['files']} files)")
    header = ("split", "clips", "frames", "minutes", "loco clips", "loco min", "loco travel m")
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    splits = meta["splits"]
    assert isinstance(splits, dict)
    for s in SPLITS:
        st = splits[s]
        print(
            f"| {s} | {st['clips']} | {st['frames']} | {st['minutes']:.1f} | "
            f"{st['locomotion_clips']} | {st['locomotion_minutes']:.1f} | "
            f"{st['locomotion_travel_m']:.0f} |"
        )
    print(
        f"unpack {meta['seconds_extract']} s, parse + retarget {meta['seconds_parse_retarget']} s,"
        f" total {meta['seconds_total']} s (times of the run that built it)"
    )
    if args.report is not None:
        _write_report(args, meta)
    return 0


def _write_report(args: argparse.Namespace, meta: dict[str, object]) -> None:
    cache = args.cache_dir or cache_dir()
    files = sorted((cache / "bandai-namco").rglob("*.bvh"), key=lambda p: p.name)
    if args.limit is not None:
        files = files[: args.limit]
    rest = default_rest_joints()
    t0 = time.perf_counter()
    err = measure_retargeting(files, rest, progress=not args.no_progress)
    seconds = time.perf_counter() - t0
    command = "glamr make-corpus " + " ".join(
        f for f in [f"--limit {args.limit}" if args.limit else "", f"--report {args.report}"] if f
    )
    result = {"command": command, "corpus": meta, "retargeting": err, "measure_seconds": seconds}
    prefix = Path(args.report)
    prefix.parent.mkdir(parents=True, exist_ok=True)
    prefix.with_suffix(".json").write_text(json.dumps(result, indent=2))
    lines = [
        "# Motion corpus: size per split and retargeting error",
        "",
        f"Made by `{command}` (Bandai Namco Research Motion Dataset 1 + 2, CC BY-NC 4.0).",
        "",
        "| split | clips | frames | minutes | locomotion clips | locomotion minutes |"
        " locomotion root travel (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    splits = meta["splits"]
    assert isinstance(splits, dict)
    for s in SPLITS:
        st = splits[s]
        lines.append(
            f"| {s} | {st['clips']} | {st['frames']} | {st['minutes']:.1f} | "
            f"{st['locomotion_clips']} | {st['locomotion_minutes']:.1f} | "
            f"{st['locomotion_travel_m']:.0f} |"
        )
    lines += [
        "",
        f"Build: {meta['files']} files; unpack {meta['seconds_extract']} s, parse + retarget "
        f"{meta['seconds_parse_retarget']} s (one process on a shared 2-core machine).",
        "",
        f"Retargeting error over {err['files']} files, {err['frames']} frames at 30 fps, the 22 "
        "mapped SMPL joints:",
        "",
        "| measure | mean | p95 | max |",
        "|---|---|---|---|",
    ]
    labels = {
        "rotation_mm": "FK with the BVH's own bone vectors (rotations alone), mm",
        "body_model_mm": "body model FK vs. the scaled BVH joints (with proportions), mm",
        "bone_angle_deg": "bone direction after FK vs. the BVH bone, degrees",
    }
    for key, label in labels.items():
        e = err[key]
        assert isinstance(e, dict)
        lines.append(f"| {label} | {e['mean']:.3g} | {e['p95']:.3g} | {e['max']:.3g} |")
    lines += [
        "",
        "The body-model row is the difference in proportions between the actors' skeleton and "
        "the body model (e.g. its pelvis joint sits 8.5 cm above the hip centre, Bandai's Hips "
        "2 cm; its arms are about 10 cm longer), not an error of the rotations; the pelvis -> "
        "hip bone angle is the same geometric difference. See docs/corpus.md.",
        "",
        "Per joint (mean):",
        "",
        "| joint | body model mm | bone angle deg |",
        "|---|---|---|",
    ]
    body, bone = err["body_model_mm"], err["bone_angle_deg"]
    assert isinstance(body, dict) and isinstance(bone, dict)
    for name, v in body["per_joint"].items():
        angle = bone["per_joint"].get(name)
        lines.append(f"| {name} | {v:.1f} | {'' if angle is None else f'{angle:.1f}'} |")
    prefix.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines[lines.index("| measure | mean | p95 | max |") - 2 :]))
    print(f"wrote {prefix.with_suffix('.md')} and {prefix.with_suffix('.json')}")
