"""Export a finished run's motion to the files other tools open (``glamr export``).

Formats (each module's docstring is the full description):

| format | file | module |
|---|---|---|
| ``bvh`` | one per person: SMPL-24 skeleton, world root motion, y up | :mod:`.bvh_writer` |
| ``npz`` | one per person: AMASS-style SMPL parameters | :mod:`.npz` |
| ``gltf`` | one .glb: skinned animated body meshes + the camera | :mod:`.gltf` |
| ``csv`` | one table: a row per person per frame | :mod:`.csv_table` |

:func:`export_run` is the API; :mod:`.cli` the command. Nothing here imports ROS: the run's
outputs bag is read with glamr_core.bagio (:mod:`.run`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from glamr_core.body_model import BodyModel, load_body_model
from glamr_core.errors import InputDataError
from glamr_core.export.run import PersonTrack, RunData, load_run

FORMATS = {"bvh": ".bvh", "npz": ".npz", "gltf": ".glb", "csv": ".csv"}
PER_PERSON = ("bvh", "npz")

__all__ = ["FORMATS", "ExportResult", "PersonTrack", "RunData", "export_run", "load_run"]


@dataclass
class ExportResult:
    """What :func:`export_run` wrote."""

    format: str
    files: list[Path]
    people: list[str]
    frames: dict[str, int]
    """Frames per person."""
    rows: int | None = None
    """csv: rows written."""
    notes: list[str] = field(default_factory=list)


def file_token(track_id: str) -> str:
    """A person id as a file-name part."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", track_id) or "_"


def model_mismatch_m(run: RunData, model: BodyModel, samples: int = 64) -> float:
    """Largest distance (m) between the published joints and ``model``'s forward kinematics of
    the published parameters, over a few person-frames: ~0 when ``model`` is the run's."""
    worst = 0.0
    for tr in run.people.values():
        idx = np.unique(np.linspace(0, tr.num_frames - 1, min(samples, tr.num_frames)).astype(int))
        j = model.joints(
            tr.body_pose[idx], tr.root_orient[idx], tr.root_position[idx], tr.betas[idx]
        )
        worst = max(worst, float(np.linalg.norm(np.asarray(j) - tr.joints[idx], axis=-1).max()))
    return worst


def _targets(fmt: str, out: Path, people: list[str]) -> list[Path]:
    ext = FORMATS[fmt]
    if fmt in PER_PERSON:
        if out.suffix == ext:
            if len(people) != 1:
                raise InputDataError(
                    f"{fmt} writes one file per person and the run has {len(people)} "
                    f"({', '.join(people)}): pass --person ID for a single file, or a folder "
                    "as --out"
                )
            return [out]
        return [out / f"person_{file_token(p)}{ext}" for p in people]
    return [out] if out.suffix == ext else [out / f"people{ext}"]


def export_run(
    run_dir: str | Path,
    fmt: str,
    people: list[str] | None = None,
    out: str | Path | None = None,
    model: BodyModel | None = None,
    fixed_skeleton: bool = False,
) -> ExportResult:
    """Export a run folder's committed motion.

    Args:
        run_dir: a ``glamr run`` output folder (or its ``outputs/`` bag).
        fmt: one of :data:`FORMATS`.
        people: person ids to export (default: everybody, in order of first appearance).
        out: a folder (created; files named ``person_<id>.<ext>`` / ``people.<ext>``) or a file
            with the format's extension; default ``run_dir/export/``.
        model: the body model (default: $GLAMR_SMPL_MODEL, else the shipped default; it should
            be the one the run used).
        fixed_skeleton: bvh only: constant bone lengths (see glamr_core.export.bvh_writer).

    Raises:
        InputDataError: unknown format, not a run folder, nobody in the run, unknown person id,
            several people for a single-file --out.
    """
    if fmt not in FORMATS:
        raise InputDataError(f"unknown export format {fmt!r}: use one of {', '.join(FORMATS)}")
    run = load_run(run_dir)
    ids = people if people else list(run.people)
    for pid in ids:
        run.person(pid)  # raises for an unknown id
    model = model if model is not None else load_body_model(None)
    notes = list(run.notes)
    mismatch = model_mismatch_m(run, model)
    if mismatch > 0.01:
        notes.append(
            f"the body model {model.name} gives joints up to {mismatch * 100:.1f} cm from the "
            "published ones: the run probably used another model (set GLAMR_SMPL_MODEL or "
            "pass --body-model)"
        )
    target = Path(out) if out is not None else run.run_dir / "export"
    files = _targets(fmt, target, ids)
    for f in files:
        f.parent.mkdir(parents=True, exist_ok=True)
    rows = None
    if fmt == "bvh":
        from glamr_core.export.bvh_writer import write_bvh

        for pid, f in zip(ids, files, strict=True):
            write_bvh(run.person(pid), model, run.frame_time_s, f, fixed_skeleton)
    elif fmt == "npz":
        from glamr_core.export.npz import write_npz

        for pid, f in zip(ids, files, strict=True):
            write_npz(run.person(pid), model, run.fps, f)
    elif fmt == "gltf":
        from glamr_core.export.gltf import write_gltf

        write_gltf(run, ids, model, files[0])
    else:
        from glamr_core.export.csv_table import write_csv

        rows = write_csv(run, ids, files[0])
    return ExportResult(fmt, files, ids, {p: run.person(p).num_frames for p in ids}, rows, notes)
