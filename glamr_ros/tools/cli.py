"""The ``glamr`` command line: one entry point, one subcommand per tool.

Each subcommand lives in its own module, which provides ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their subcommand runs, so ``glamr --help``
is instant. To add a subcommand, add one line to :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from glamr_core.errors import GlamrError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "play": ("glamr_ros.tools.bag_player", "replay a rosbag2 bag (MCAP) onto ROS topics"),
    "record": ("glamr_ros.tools.recorder", "record topics to a rosbag2 MCAP bag"),
    "launch": ("glamr_ros.graph.launcher", "start a set of nodes described in a YAML launch file"),
    "make-bag": (
        "glamr_ros.tools.make_bag",
        "make an image bag from a video (optional virtual camera)",
    ),
    "bench-player": ("glamr_ros.tools.bench_player", "benchmark player->subscriber throughput"),
    "make-corpus": ("glamr_core.corpus.cli", "unpack, retarget and cache the motion corpus"),
    "make-synth": ("glamr_core.synth.cli", "build synthetic dynamic-camera benchmark sequences"),
    "eval": ("glamr_core.eval_cli", "score a result bag against a ground-truth bag"),
    "eval-suite": ("glamr_core.eval_suite", "build the synthetic suite, run a method, score it"),
    "run": ("glamr_ros.tools.run_offline", "replay a bag through the whole GLAMR graph (offline)"),
    "bench-graph": (
        "glamr_ros.tools.bench_graph",
        "benchmark the whole graph: processes vs composed",
    ),
    "import-smpl": ("glamr_core.body_model", "convert an official SMPL .pkl into a clean .npz"),
    "train": ("glamr_core.training.cli", "train the stage II / III networks"),
    "bench-infiller": ("glamr_core.bench.infiller", "benchmark stage II on the corpus test split"),
    "bench-trajectory": ("glamr_core.bench.trajectory", "benchmark stage III on the test split"),
    "bench-stream": ("glamr_core.bench.stream", "cost of the II / III streams per person-frame"),
    "bench-pipeline": ("glamr_core.bench.pipeline", "stages II-IV on the synthetic suite"),
    "bench-uncertainty": ("glamr_core.bench.uncertainty",
                          "root-position covariance calibration and velocity error"),
    "robot-sim": ("glamr_ros.tools.robot_sim", "publish a bag as a live robot camera (images, TF)"),
    "robot-planner": ("glamr_ros.tools.robot_planner", "listen to the outputs as a planner would"),
    "bench-camera-motion": ("glamr_core.bench.camera_motion", "image camera rotation + E_vo vs GT"),
    "export": ("glamr_core.export.cli", "export a run's motion: bvh, npz (AMASS), gltf, csv"),
    "run-many": ("glamr_ros.tools.run_many", "glamr run over many bags on Ray (resumable)"),
    "soak": ("glamr_ros.tools.soak", "a long looped glamr run: RSS per node, Ctrl-C stop time"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="glamr",
        description="GLAMR-ROS: global human mesh recovery from a moving camera, as ROS 2 nodes.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        if argv and argv[0] not in ("-h", "--help"):
            parser.print_usage(sys.stderr)
            print(f"glamr: unknown command {argv[0]!r}", file=sys.stderr)
            return 2
        parser.print_help()
        return 0
    name, rest = argv[0], argv[1:]
    module_name, help_text = COMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and module_name.startswith(err.name):
            print(f"glamr {name}: not available in this build ({err})", file=sys.stderr)
            return 2
        raise
    sub = argparse.ArgumentParser(prog=f"glamr {name}", description=help_text)
    module.add_arguments(sub)
    args = sub.parse_args(rest)
    try:
        return int(module.run(args))
    except GlamrError as err:
        print(f"glamr {name}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
