"""``glamr train MODEL``: train one of the learned stages in the foreground or background.

Examples::

    nohup nice -n 10 env OMP_WAIT_POLICY=PASSIVE glamr train infiller --steps 3000 \\
        --out build/train/infiller > build/train/infiller.out 2>&1 &
    glamr train trajectory --steps 2000 --batch 32 --out build/train/trajectory

Re-running the same command resumes from ``<out>/ckpt.pt``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from glamr_core.corpus import SPLIT_SCHEMES
from glamr_core.errors import ConfigError, ModelError
from glamr_core.paths import repo_root
from glamr_core.training.train import (
    MODELS,
    WEIGHT_FILES,
    TrainConfig,
    evaluate,
    publish_weights,
    train,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``glamr train`` arguments."""
    parser.add_argument("model", choices=sorted(MODELS), help="which network to train")
    parser.add_argument("--steps", type=int, default=3000, help="optimiser steps (default 3000)")
    parser.add_argument("--batch", type=int, default=64, help="windows per step (default 64)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (resumes there)")
    parser.add_argument("--lr", type=float, default=1e-3, help="peak learning rate")
    parser.add_argument(
        "--max-minutes",
        type=float,
        default=0.0,
        help="wall-clock budget; the LR schedule ends with it (0: none)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--val-every", type=int, default=500, help="steps between validations")
    parser.add_argument(
        "--ckpt-every-s",
        type=float,
        default=180.0,
        help="seconds between checkpoints (default 180)",
    )
    parser.add_argument(
        "--seq-len",
        type=int,
        default=100,
        help="trajectory training window in frames (default 100)",
    )
    parser.add_argument("--fp32", action="store_true", help="export fp32 instead of fp16")
    parser.add_argument(
        "--publish",
        action="store_true",
        help="do not train: copy <out>/<model>.pt to glamr_core/weights/",
    )
    parser.add_argument(
        "--kl-warmup",
        type=float,
        nargs=2,
        default=(0.0, 0.2),
        metavar=("START", "END"),
        help="KL weight 0 before START, full at END (fractions of the schedule)",
    )
    parser.add_argument(
        "--evaluate",
        type=Path,
        nargs="+",
        default=None,
        metavar="WEIGHTS",
        help="do not train: print the validation metrics of these exported weight files on "
        "--eval-split (--out is not used)",
    )
    parser.add_argument(
        "--eval-split",
        default="val",
        help="--evaluate: the split of --split-scheme (val; heldout with --split-scheme kinds)",
    )
    parser.add_argument(
        "--split-scheme",
        choices=SPLIT_SCHEMES,
        default="file",
        help="corpus split: file (by file-name hash, the product) or kinds (whole kinds held "
        "out, glamr_core.corpus.HELD_OUT_KINDS; docs/corpus.md)",
    )
    parser.add_argument(
        "--bf16",
        action="store_true",
        help="bf16 autocast for the training passes (CPU AMX)",
    )


def run(args: argparse.Namespace) -> int:
    """Train (prints one JSON line per log interval), or with --publish copy the weights."""
    if args.evaluate:
        cfg = TrainConfig(model=args.model, out=Path("."), split_scheme=args.split_scheme)
        res = evaluate(cfg, args.evaluate, args.eval_split)
        print(json.dumps({"model": args.model, "split": args.eval_split,
                          "split_scheme": args.split_scheme, "metrics": res}, indent=1))
        return 0
    if args.out is None:
        raise ConfigError("--out is required (the training's folder)")
    if args.publish:
        src = args.out / WEIGHT_FILES[args.model]
        if not src.is_file():
            raise ModelError(f"{src} not found: train first (same --out)")
        dst = repo_root() / "glamr_core" / "weights" / WEIGHT_FILES[args.model]
        print(f"published {publish_weights(src, dst)}")
        return 0
    cfg = TrainConfig(
        model=args.model, out=args.out, steps=args.steps, batch=args.batch, lr=args.lr,
        max_minutes=args.max_minutes, threads=args.threads, seed=args.seed,
        val_every=args.val_every, ckpt_every_s=args.ckpt_every_s, seq_len=args.seq_len,
        fp16_export=not args.fp32, bf16=args.bf16, kl_warmup=tuple(args.kl_warmup),
        split_scheme=args.split_scheme,
    )  # fmt: skip
    train(cfg)
    return 0
