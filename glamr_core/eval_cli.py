"""``glamr eval RESULT_BAG [RESULT_BAG ...] --gt GT_BAG``: score results against ground truth.

Reads the world-frame results (/humans/global_poses, glamr_msgs/HumanPoseArray, committed
frames only, and /glamr/camera_pose, geometry_msgs/PoseStamped T_world_cam) from each result bag
and the ground truth (/gt/humans, /gt/camera_pose, as ``glamr make-synth`` writes) from GT_BAG,
matches frames by stamp and people by id, prints the metrics table (glamr_core.evaluation) and,
with ``--out PREFIX``, writes PREFIX.json and PREFIX.md. Several result bags of one sequence are
samples of a probabilistic method: PA-MPJPE on invisible frames is then best-of-k.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from glamr_core import evaluation as E
from glamr_core.bench.report import out_prefix, write_report
from glamr_core.errors import ConfigError
from glamr_core.synth.bags import (
    TOPIC_RESULT_CAMERA,
    TOPIC_RESULT_HUMANS,
    read_result_bag,
    read_sequence_bag,
)
from glamr_core.types import INTERNAL_FPS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", nargs="+", type=Path, help="result bag(s) of one sequence")
    parser.add_argument("--gt", type=Path, required=True, help="ground-truth sequence bag")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the table to OUT.json and OUT.md")  # fmt: skip
    parser.add_argument("--humans-topic", default=TOPIC_RESULT_HUMANS)
    parser.add_argument("--camera-topic", default=TOPIC_RESULT_CAMERA)
    parser.add_argument("--no-pve", action="store_true", help="skip G-PVE (no mesh vertices)")
    parser.add_argument("--name", default=None, help="sequence name in the table")


def evaluate_bags(
    results: list[Path],
    gt: Path,
    name: str | None = None,
    humans_topic: str = TOPIC_RESULT_HUMANS,
    camera_topic: str | None = TOPIC_RESULT_CAMERA,
    pve: bool = True,
) -> E.SequenceScore:
    """Score result bag(s) against a sequence bag."""
    seq = read_sequence_bag(gt)
    fps = float(seq.info.get("fps", INTERNAL_FPS))
    runs = [read_result_bag(r, humans_topic, camera_topic) for r in results]
    vf = None
    if pve:
        from glamr_core.synth.bodyfns import vertices_fn

        vf = vertices_fn()
    label = name or str(seq.info.get("spec", {}).get("name", gt.name))
    return E.score_sequence(label, runs, seq.ground_truth, fps, vf)


def run(args: argparse.Namespace) -> int:
    if not args.gt.exists():
        raise ConfigError(
            f"ground-truth bag {args.gt} does not exist; make it with glamr make-synth"
        )
    score = evaluate_bags(
        list(args.results), args.gt, args.name, args.humans_topic, args.camera_topic,
        not args.no_pve,
    )  # fmt: skip
    rows = [(score.name, score.total)] + [(f"  {pid}", sc) for pid, sc in score.people.items()]
    print(E.table_text(rows))
    if score.missing_people:
        print(f"people never in the result (coverage 0): {', '.join(score.missing_people)}")
    if args.out is not None:
        report = E.scores_to_json([score], None)
        command = "glamr eval " + " ".join(str(r) for r in args.results) + f" --gt {args.gt}"
        m, j = write_report(
            out_prefix(args.out), f"Scores of `{score.name}` against its ground truth",
            E.table_markdown(rows), report, command=command, config=args,
        )  # fmt: skip
        print(f"wrote {j} and {m}")
    return 0
