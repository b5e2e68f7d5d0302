"""``glamr make-synth``: build the benchmark suite, or one sequence from BVH files.

- ``glamr make-synth`` builds the fixed suite (glamr_core.synth.suite, version SUITE_VERSION)
  into ``<repo>/data_cache/synth/<version>/`` (``--out`` to change), building the motion corpus
  first if needed; ``--only NAME ...`` limits it to some sequences, ``--force`` regenerates.
- ``glamr make-synth --bvh A.bvh [B.bvh ...] --skeleton auto|bandai-namco|cmu|cmu-asf|FILE``
  builds one sequence from those files (retargeted with glamr_core.corpus), with the camera
  path and other settings from ``--spec FILE.yaml`` (any SequenceSpec fields: name, seed,
  duration_s, num_people, camera: {kind, distance, ...}, scene: {...}, noise: {...}) and/or
  the flags below (flags win).
  Output: ``<out>/<name>`` (default ``data_cache/synth/custom/<name>``).

Example spec::

    name: my_orbit
    seed: 7
    duration_s: 30
    num_people: 2
    camera: {kind: orbit, distance: 6.0, orbit_speed_deg_s: 10, jitter_deg: 2.0}
    noise: {pose_sigma_deg: 6.0}
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

from glamr_core.errors import ConfigError
from glamr_core.odometry import add_tf_arguments, tf_drift
from glamr_core.synth.bags import read_sequence_bag, write_sequence_bag
from glamr_core.synth.camera import CAMERA_KINDS
from glamr_core.synth.scene import SequenceSpec
from glamr_core.synth.stats import observation_stats
from glamr_core.synth.suite import (
    SUITE_VERSION,
    SUITE_VERSIONS,
    build_suite,
    bvh_pool,
    default_suite_dir,
    generate,
    suite_specs,
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None, help="output folder")
    parser.add_argument("--force", action="store_true", help="regenerate existing bags")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="suite mode: only these sequences")  # fmt: skip
    parser.add_argument("--list", action="store_true", help="list the suite's sequences")
    parser.add_argument("--suite", choices=SUITE_VERSIONS, default=SUITE_VERSION,
                        help="suite version (v2: steering by clip choice, every turn visible "
                        "in the body pose)")  # fmt: skip
    parser.add_argument("--stats", action="store_true",
                        help="suite mode: print the measured stage I noise statistics")  # fmt: skip
    parser.add_argument("--bvh", nargs="+", type=Path, default=None,
                        help="build one sequence from these BVH files")  # fmt: skip
    parser.add_argument("--skeleton", default="auto",
                        help="BVH skeleton mapping: auto (the built-in one that fits), "
                             "bandai-namco, cmu, cmu-asf, or a mapping file (.json/.yaml, "
                             "glamr_core.corpus.mappings.load_mapping)")  # fmt: skip
    parser.add_argument("--spec", type=Path, default=None, help="YAML sequence spec")
    parser.add_argument("--name", default=None)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds; in suite mode with --only, those sequences made this "
                             "long, each named NAME_<D>s (e.g. walk_2p_60s)")  # fmt: skip
    parser.add_argument("--people", type=int, default=None)
    parser.add_argument("--camera", choices=CAMERA_KINDS, default=None, help="camera path kind")
    add_tf_arguments(parser)


def _load_yaml(path: Path) -> dict[str, Any]:
    import yaml

    if not path.is_file():
        raise ConfigError(f"spec file {path} does not exist")
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict):
        raise ConfigError(f"spec file {path} must hold a mapping of SequenceSpec fields")
    return data


def single_spec(args: argparse.Namespace) -> SequenceSpec:
    """The SequenceSpec from --spec and the flags."""
    d: dict[str, Any] = _load_yaml(args.spec) if args.spec else {}
    d.setdefault("name", "custom")
    d.setdefault("seed", 0)
    d.setdefault("duration_s", 30.0)
    d.setdefault("num_people", 1)
    if args.name is not None:
        d["name"] = args.name
    if args.seed is not None:
        d["seed"] = args.seed
    if args.duration is not None:
        d["duration_s"] = args.duration
    if args.people is not None:
        d["num_people"] = args.people
    if args.camera is not None:
        cam = dict(d.get("camera", {}))
        cam["kind"] = args.camera
        d["camera"] = cam
    try:
        return SequenceSpec.from_dict(d)
    except TypeError as err:
        raise ConfigError(f"bad sequence spec: {err}") from err


def suite_selection(version: str, only: list[str] | None, duration: float | None
                    ) -> list[SequenceSpec]:  # fmt: skip
    """The suite's sequences to build: all, or ``only`` these; with ``duration`` (needs
    ``only``) each made that many seconds long and named ``NAME_<D>s`` (the same seeds and
    settings otherwise, e.g. a 1-minute clip for issue 19's offline speed figure)."""
    specs = suite_specs(version=version)
    if only:
        names = {s.name for s in specs}
        unknown = sorted(set(only) - names)
        if unknown:
            raise ConfigError(f"unknown sequences {unknown}; the suite has {sorted(names)}")
        specs = [s for s in specs if s.name in set(only)]
        if duration is not None:
            d = float(duration)
            specs = [dataclasses.replace(s, name=f"{s.name}_{d:g}s", duration_s=d) for s in specs]
    elif duration is not None:
        raise ConfigError("--duration in suite mode needs --only NAME ...")
    return specs


def run(args: argparse.Namespace) -> int:
    if args.list:
        for s in suite_specs():
            print(
                f"{s.name:18s} {s.duration_s:5.0f} s  {s.num_people} people  camera {s.camera.kind}"
            )
        return 0
    if args.bvh:
        spec = single_spec(args)
        pool = bvh_pool(args.bvh, args.skeleton)
        out_root = args.out or default_suite_dir().parent / "custom"
        out_root.mkdir(parents=True, exist_ok=True)
        bag = out_root / spec.name
        if bag.exists():
            if not args.force:
                raise ConfigError(f"{bag} exists; pass --force to overwrite or pick another --name")
            shutil.rmtree(bag)
        seq = generate(spec, pool)
        write_sequence_bag(seq, bag, tf_drift(args))
        for p in seq.people:
            clips = ", ".join(p.clips[:6]) + (" ..." if len(p.clips) > 6 else "")
            print(f"{p.track_id}: clips {clips}; visible {p.visible.mean():.0%}, "
                  f"detected {p.detected.mean():.0%}")  # fmt: skip
        print(f"wrote {bag} ({seq.num_frames} frames, generator {SUITE_VERSION})")
        return 0
    specs = suite_selection(args.suite, args.only, args.duration)
    out = args.out or default_suite_dir(args.suite)
    if args.tf and args.out is None:
        out = out.with_name(out.name + "-tf")
    print(f"building suite {args.suite} into {out}")
    paths = build_suite(out, specs, force=args.force, version=args.suite, tf=tf_drift(args))
    print(f"{len(paths)} sequence bags in {out}")
    if args.stats:
        stats = observation_stats([read_sequence_bag(p) for p in paths])
        (out / "noise_stats.json").write_text(json.dumps(stats, indent=1, sort_keys=True) + "\n")
        for k, v in stats.items():
            print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")
    return 0
