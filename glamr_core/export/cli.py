"""``glamr export RUN_DIR --format bvh|npz|gltf|csv [--person ID] [--out PATH]``."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from glamr_core.export import FORMATS, export_run

EPILOG = """\
what each format holds (all from the committed frames of the run's /humans/global_poses and
/glamr/camera_pose; infilled frames included and flagged):
  bvh   one file per person: the SMPL-24 skeleton with the body model's rest offsets, the pelvis's
        world motion, every joint's rotation (Z X Y Euler, degrees), metres. Y up: the world's
        (x, y, z) is written (x, z, -y); Blender's BVH import with its default axes and scale 1
        brings back the z-up world. Frame time = the median step of the stamps. Joints carry
        position channels for the per-frame shape (exact joints); --fixed-skeleton gives
        rotations only on the mean shape's bones.
  npz   one file per person, AMASS-style: trans, root_orient, pose_body (joints 1-21),
        pose_hand, poses (72), betas, mocap_framerate, gender; plus observed, present,
        stamps_ns, frame_index, root_position, joints (world), confidence.
  gltf  one .glb: every person as a skinned body mesh (the body model, mean shape) animated
        over the run's stamps, and the camera (animated) with its path as a line. Y up, metres.
  csv   one row per person per frame: stamp_s, stamp_ns, frame_index, id, observed, present,
        confidence, x y z (pelvis, world, z up), vx vy vz speed (m/s), heading_deg.

--out: a folder (default RUN_DIR/export/; files person_<id>.bvh|.npz, people.glb, people.csv)
or a file with the format's extension (bvh / npz: with one person). Existing files are replaced.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr export``."""
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument(
        "run_dir", type=Path, help="a folder written by `glamr run` (or its outputs/ bag)"
    )
    parser.add_argument("--format", required=True, choices=list(FORMATS), help="file format")
    parser.add_argument(
        "--person",
        action="append",
        default=[],
        metavar="ID",
        help="only this person id (repeat for several; default: everybody)",
    )
    parser.add_argument("--out", type=Path, default=None, help="output folder or file")
    parser.add_argument(
        "--body-model",
        type=Path,
        default=None,
        help="SMPL-format .npz / .pkl the run used (default: $GLAMR_SMPL_MODEL, "
        "else the shipped default)",
    )
    parser.add_argument(
        "--fixed-skeleton",
        action="store_true",
        help="bvh: constant bone lengths (mean shape), rotation channels only",
    )


def run(args: argparse.Namespace) -> int:
    """``glamr export``: write the files and say what they hold."""
    from glamr_core.body_model import load_body_model

    model = load_body_model(args.body_model) if args.body_model else None
    res = export_run(
        args.run_dir, args.format, args.person or None, args.out, model, args.fixed_skeleton
    )
    where = os.path.commonpath([str(f.parent) for f in res.files])
    frames = sum(res.frames.values())
    what = f"{len(res.files)} file(s) in {where}"
    if args.format == "csv":
        what = f"{res.files[0]} ({res.rows} rows)"
    elif args.format == "gltf":
        what = str(res.files[0])
    print(
        f"glamr export: {args.format}: {len(res.people)} people, {frames} person-frames -> {what}"
    )
    for note in res.notes:
        print(f"glamr export: note: {note}")
    return 0
