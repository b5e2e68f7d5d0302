"""A finished ``glamr run`` folder, read back for export: the committed frames, per person.

:func:`load_run` takes a run folder (``glamr run BAG --out DIR`` wrote ``DIR/outputs/``) or an
outputs bag itself, and returns a :class:`RunData`: the committed frames of
/humans/global_poses (one per stamp, in stamp order) with /glamr/camera_pose, and one
:class:`PersonTrack` per person id.

A person's track spans the run's frames from the person's first to last appearance. Frames where
stage IV infilled the person are included (``observed`` false); a frame inside that span where
the person is absent from /humans/global_poses altogether (the tracker dropped and re-found the
id) holds the previous frame's body and is marked ``present`` false, so every format gets an
evenly sampled track.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from glamr_core import bagio, msgconv
from glamr_core.errors import BagError, InputDataError
from glamr_core.types import CameraIntrinsics, FrameWorldPoses, HumanPose

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

HUMANS_TOPIC = "/humans/global_poses"
CAMERA_TOPIC = "/glamr/camera_pose"
OBS_TOPIC = "/glamr/observations"
CAMERA_INFO_TOPIC = "/camera/camera_info"


@dataclass
class PersonTrack:
    """One person over the run's frames from first to last appearance (T frames).

    Attributes:
        track_id: the id on /humans/global_poses.
        frame_index: (T,) stage IV frame indices.
        stamps_ns: (T,) source image stamps.
        present: (T,) false where the person was missing from the frame (body held).
        observed: (T,) true where the person was visible (false: infilled, or not present).
        confidence: (T,).
        body_pose: (T, 23, 3) axis-angle, radians.
        root_orient: (T, 3) axis-angle, world (z up).
        root_position: (T, 3) pelvis, world, metres.
        betas: (T, B).
        joints: (T, 24, 3) world, metres (what stage IV published).
    """

    track_id: str
    frame_index: IntArray
    stamps_ns: IntArray
    present: BoolArray
    observed: BoolArray
    confidence: FloatArray
    body_pose: FloatArray
    root_orient: FloatArray
    root_position: FloatArray
    betas: FloatArray
    joints: FloatArray

    @property
    def num_frames(self) -> int:
        return int(self.stamps_ns.shape[0])

    def mean_betas(self) -> FloatArray:
        """The shape of the person: betas averaged over the frames where present."""
        b = self.betas[self.present] if self.present.any() else self.betas
        return np.asarray(b.mean(axis=0), dtype=np.float64)


@dataclass
class RunData:
    """What a run folder holds for export (see the module docstring)."""

    run_dir: Path
    bag: Path
    frames: list[FrameWorldPoses]
    stamps_ns: IntArray
    T_world_cam: FloatArray  # (N, 4, 4); NaN where the bag has no camera pose
    people: dict[str, PersonTrack]
    intrinsics: CameraIntrinsics | None = None
    summary: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def frame_time_s(self) -> float:
        """Seconds between frames: the median step of the committed stamps (0.1 if one frame)."""
        if self.stamps_ns.size < 2:
            return 0.1
        return float(np.median(np.diff(self.stamps_ns))) / 1e9

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    def person(self, track_id: str) -> PersonTrack:
        """The track of ``track_id``.

        Raises:
            InputDataError: no such person (the message lists the ids).
        """
        if track_id not in self.people:
            raise InputDataError(
                f"{self.run_dir}: no person {track_id!r}; the run has "
                f"{', '.join(self.people) or 'nobody'}"
            )
        return self.people[track_id]


def find_outputs_bag(path: Path) -> Path:
    """The outputs bag of a run folder, or ``path`` itself when it is a bag.

    Raises:
        InputDataError: neither a run folder nor a bag.
    """
    if not path.exists():
        raise InputDataError(f"{path} does not exist: give a folder written by `glamr run`")
    if path.is_dir() and (path / "outputs" / "metadata.yaml").exists():
        return path / "outputs"
    if (path.is_dir() and (path / "metadata.yaml").exists()) or path.suffix == ".mcap":
        return path
    raise InputDataError(
        f"{path} is not a glamr run folder: it has no outputs/ bag "
        "(make one with `glamr run BAG --out DIR`, then export DIR)"
    )


def load_run(path: str | Path) -> RunData:
    """Read a run folder (or its outputs bag) for export.

    Raises:
        InputDataError: not a run folder, the bag has no /humans/global_poses, or nobody was
            found in the run.
        BagError: the bag cannot be read.
    """
    p = Path(path)
    bag = find_outputs_bag(p)
    run_dir = p if bag != p else p.parent
    with bagio.BagReader(bag) as r:
        if HUMANS_TOPIC not in r.topics:
            raise InputDataError(
                f"{bag} has no {HUMANS_TOPIC}: it is not the outputs bag of a glamr run "
                f"(its topics: {', '.join(sorted(r.topics)) or 'none'})"
            )
        from glamr_core.synth.bags import read_poses

        cam = CAMERA_TOPIC if CAMERA_TOPIC in r.topics else None
        frames = read_poses(r, HUMANS_TOPIC, cam)
        intrinsics = _intrinsics(r)
    notes: list[str] = []
    committed = [f for f in frames if f.committed]
    if len(committed) < len(frames):
        notes.append(f"{len(frames) - len(committed)} provisional (uncommitted) frames left out")
    by_stamp: dict[int, FrameWorldPoses] = {}
    for f in committed:
        by_stamp.setdefault(f.stamp_ns, f)
    if len(by_stamp) < len(committed):
        notes.append(f"{len(committed) - len(by_stamp)} duplicate frames left out")
    frames = [by_stamp[s] for s in sorted(by_stamp)]
    if not frames:
        raise InputDataError(f"{bag}: no committed frames on {HUMANS_TOPIC}; nothing to export")
    people = _tracks(frames)
    if not people:
        raise InputDataError(
            f"{bag}: nobody in the run ({len(frames)} frames, no person on {HUMANS_TOPIC}); "
            "nothing to export"
        )
    summary = None
    if (run_dir / "summary.json").exists():
        try:
            summary = json.loads((run_dir / "summary.json").read_text())
        except (OSError, ValueError):
            summary = None
    return RunData(
        run_dir=run_dir,
        bag=bag,
        frames=frames,
        stamps_ns=np.array([f.stamp_ns for f in frames], dtype=np.int64),
        T_world_cam=np.stack([np.asarray(f.T_world_cam, dtype=np.float64) for f in frames]),
        people=people,
        intrinsics=intrinsics,
        summary=summary,
        notes=notes,
    )


def _intrinsics(r: bagio.BagReader) -> CameraIntrinsics | None:
    try:
        if OBS_TOPIC in r.topics:
            for m in r.messages([OBS_TOPIC]):
                return msgconv.msg_to_observations(r.deserialize(m)).intrinsics
        if CAMERA_INFO_TOPIC in r.topics:
            for m in r.messages([CAMERA_INFO_TOPIC]):
                return msgconv.camera_info_to_intrinsics(r.deserialize(m))
    except (BagError, InputDataError):
        return None
    return None


def _tracks(frames: list[FrameWorldPoses]) -> dict[str, PersonTrack]:
    """One PersonTrack per id, in order of first appearance."""
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    for i, f in enumerate(frames):
        for h in f.humans:
            first.setdefault(h.track_id, i)
            last[h.track_id] = i
    out: dict[str, PersonTrack] = {}
    for tid, i0 in first.items():
        rows: list[tuple[FrameWorldPoses, HumanPose, bool]] = []
        prev: HumanPose | None = None
        for f in frames[i0 : last[tid] + 1]:
            found = next((x for x in f.humans if x.track_id == tid), None)
            body = found if found is not None else prev
            assert body is not None  # the span starts where the person is present
            rows.append((f, body, found is not None))
            prev = body
        out[tid] = PersonTrack(
            track_id=tid,
            frame_index=np.array([f.frame_index for f, _, _ in rows], dtype=np.int64),
            stamps_ns=np.array([f.stamp_ns for f, _, _ in rows], dtype=np.int64),
            present=np.array([p for _, _, p in rows], dtype=bool),
            observed=np.array([p and h.observed for _, h, p in rows], dtype=bool),
            confidence=np.array([h.confidence if p else 0.0 for _, h, p in rows]),
            body_pose=np.stack([np.asarray(h.body_pose).reshape(23, 3) for _, h, _ in rows]),
            root_orient=np.stack([np.asarray(h.root_orient) for _, h, _ in rows]),
            root_position=np.stack([np.asarray(h.root_position) for _, h, _ in rows]),
            betas=np.stack([np.asarray(h.betas) for _, h, _ in rows]),
            joints=np.stack([np.asarray(h.joints).reshape(24, 3) for _, h, _ in rows]),
        )
    return out
