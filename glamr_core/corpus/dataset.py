"""The cached motion corpus: the Bandai Namco Research Motion Dataset 1 + 2 (CC BY-NC 4.0),
retargeted to SMPL-24 (:mod:`glamr_core.corpus.retargeting`) and stored as a fixed train / val /
test split (80 / 10 / 10 % by file name hash): :func:`build_corpus` (``glamr make-corpus``),
:func:`load_split`, :class:`MotionDataset`, :class:`MotionClip`; see docs/corpus.md.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tarfile
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from glamr_core import geometry as geo
from glamr_core import kinematics
from glamr_core.bvh import read_bvh
from glamr_core.corpus.mappings import BANDAI_MAPPING
from glamr_core.corpus.retargeting import retarget
from glamr_core.errors import InputDataError
from glamr_core.paths import data_file, repo_root
from glamr_core.types import INTERNAL_FPS

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]


CORPUS_VERSION = 1
ARCHIVE_RELATIVE = "bandai-namco-motion/bandai-namco-research-motiondataset-bvh.tar.xz"
SPLITS: tuple[str, ...] = ("train", "val", "test")
#: Cumulative upper bounds of the file-name hash (in [0, 1)) per split: 80 / 10 / 10 %.
SPLIT_BOUNDS: tuple[float, ...] = (0.8, 0.9, 1.0)
#: Contents with root motion (walking, running); every other content is a gesture.
LOCOMOTION_CONTENTS = frozenset(
    {"walk", "walk-back", "walk-left", "walk-right", "walk-turn-left", "walk-turn-right",
     "run", "dash"}
)  # fmt: skip
_NAME_RE = re.compile(r"^(dataset-\d+)_([a-z0-9-]+)_([a-z0-9-]+)_(\d+)$")
_TAG_KEYS = ("dataset", "content", "style", "take", "category")

SPLIT_SCHEMES: tuple[str, ...] = ("file", "kinds")
"""How :func:`load_split` splits the corpus. ``file``: the fixed split by file-name hash
(:func:`split_of`; holds out takes). ``kinds``: the same split with every clip of a
:data:`HELD_OUT_KINDS` kind removed from train / val / test, plus the split ``heldout`` = all
those clips (from every file split): whole kinds never seen in training (docs/corpus.md)."""

#: Performers, recognised by the BVH rig (the bone offsets of the file's HIERARCHY, identical
#: for every file of a group; the release does not name its actors). Dataset 2 has three rigs,
#: each recording whole styles; dataset 1 has two rigs for all styles but ``normal`` (which
#: spreads over four), so its ``normal`` clips get no performer. Checked against the BVH
#: headers by tests/core/test_corpus_heldout.py when the archive is unpacked.
PERFORMERS: dict[tuple[str, str], str] = {
    **{("dataset-2", s): "d2-rig-6e858aa8" for s in ("active", "elderly", "exhausted")},
    **{("dataset-2", s): "d2-rig-cb32cfc2" for s in ("feminine", "youthful")},
    **{("dataset-2", s): "d2-rig-6897c6c9" for s in ("masculine", "normal")},
    **{("dataset-1", s): "d1-rig-e5040cd2" for s in
       ("active", "childish", "chimpira", "giant", "masculinity", "old", "tired")},
    **{("dataset-1", s): "d1-rig-62325d88" for s in
       ("angry", "feminine", "happy", "musical", "not-confident", "proud", "sad")},
}  # fmt: skip


def performer_of(tags: Mapping[str, str]) -> str:
    """The performer (BVH rig, :data:`PERFORMERS`) of a clip's tags, or "unknown"."""
    return PERFORMERS.get((tags.get("dataset", ""), tags.get("style", "")), "unknown")


@dataclass(frozen=True)
class HeldOutKinds:
    """Whole kinds of the corpus kept out of training by the ``kinds`` split scheme: a clip is
    held out when any one of its content, style or performer is listed."""

    contents: frozenset[str]
    """Motion types (the ``content`` tag)."""
    styles: frozenset[str]
    """Styles (the ``style`` tag, in either dataset)."""
    performers: frozenset[str]
    """Performers (:func:`performer_of`)."""

    def reasons(self, tags: Mapping[str, str]) -> list[str]:
        """Which of the kinds hold this clip out (empty: it is not held out)."""
        out = []
        if tags.get("content") in self.contents:
            out.append(f"content={tags['content']}")
        if tags.get("style") in self.styles:
            out.append(f"style={tags['style']}")
        if performer_of(tags) in self.performers:
            out.append(f"performer={performer_of(tags)}")
        return out

    def holds_out(self, tags: Mapping[str, str]) -> bool:
        return bool(self.reasons(tags))


HELD_OUT_KINDS = HeldOutKinds(
    # walking backwards and dashing: the two locomotion types of dataset 1 that no other
    # content resembles (walk-turn-left would be walk-turn-right mirrored by the augmentation)
    contents=frozenset({"walk-back", "dash"}),
    # the tired style under both datasets' names
    styles=frozenset({"exhausted", "tired"}),
    # the dataset-2 performer of the feminine and youthful styles
    performers=frozenset({"d2-rig-cb32cfc2"}),
)
"""What the ``kinds`` scheme holds out (docs/corpus.md gives the clip and frame counts)."""


def cache_dir() -> Path:
    """The corpus cache: ``$GLAMR_CACHE_DIR`` if set, else ``<repo>/data_cache`` (gitignored)."""
    override = os.environ.get("GLAMR_CACHE_DIR")
    return Path(override).expanduser().resolve() if override else repo_root() / "data_cache"


def clip_tags(name: str) -> dict[str, str]:
    """Tags parsed from a Bandai file name ``dataset-N_{content}_{style}_{take}``.

    Returns:
        {"dataset", "content", "style", "take", "category"}; category is "locomotion" for
        :data:`LOCOMOTION_CONTENTS`, else "gesture"; names that do not parse give "unknown".
    """
    m = _NAME_RE.match(Path(name).stem)
    if not m:
        return dict.fromkeys(_TAG_KEYS, "unknown")
    ds, content, style, take = m.groups()
    category = "locomotion" if content in LOCOMOTION_CONTENTS else "gesture"
    return {"dataset": ds, "content": content, "style": style, "take": take, "category": category}


def split_of(name: str) -> str:
    """The fixed split of a file, from the SHA-1 of its stem (independent of the file list)."""
    h = int(hashlib.sha1(Path(name).stem.encode()).hexdigest()[:8], 16) / 2.0**32
    for split, bound in zip(SPLITS, SPLIT_BOUNDS, strict=True):
        if h < bound:
            return split
    return SPLITS[-1]


def default_rest_joints() -> FloatArray:
    """(24, 3) mean-shape rest joints of the body model in use (canonical frame, metres):
    ``$GLAMR_SMPL_MODEL`` if set, else the committed default self-made model."""
    import torch

    from glamr_core.body_model import load_body_model

    rest = load_body_model(dtype=torch.float64).rest_joints()
    return np.asarray(rest.detach().cpu().numpy(), dtype=np.float64)


@dataclass(frozen=True)
class MotionClip:
    """One clip of a :class:`MotionDataset` (the arrays are views into the split's arrays).

    Attributes:
        name: the source file's stem.
        tags: see :func:`clip_tags`.
        fps: frames per second.
        body_pose: (T, 23, 3) float32 axis-angle.
        root_orient: (T, 3) float32 axis-angle, z-up world.
        root_position: (T, 3) float32 pelvis position, metres.
        rest_joints: (24, 3) the body model rest joints the clip was retargeted for.
    """

    name: str
    tags: Mapping[str, str]
    fps: float
    body_pose: Float32Array
    root_orient: Float32Array
    root_position: Float32Array
    rest_joints: FloatArray

    @property
    def num_frames(self) -> int:
        return int(self.body_pose.shape[0])

    def local_rotations(self) -> FloatArray:
        """(T, 24, 3, 3) float64 local rotations (joint 0 = root orientation)."""
        aa = np.concatenate([self.root_orient[:, None], self.body_pose], axis=1)
        return np.asarray(geo.axis_angle_to_matrix(aa.astype(np.float64)))

    def joints(self, rest_joints: FloatArray | None = None) -> FloatArray:
        """(T, 24, 3) world joint positions by SMPL FK (default: the clip's rest joints)."""
        rest = self.rest_joints if rest_joints is None else np.asarray(rest_joints, np.float64)
        return kinematics.joints(
            rest, self.local_rotations(), root_position=self.root_position.astype(np.float64)
        )


@dataclass(frozen=True)
class MotionDataset:
    """One split of the cached corpus: concatenated float32 arrays plus per-clip offsets.

    Attributes:
        split: "train", "val" or "test".
        fps: frames per second of every clip.
        body_pose: (N, 23, 3) float32, all clips concatenated.
        root_orient: (N, 3) float32.
        root_position: (N, 3) float32.
        clip_start: (C + 1,) int64: clip i is frames ``clip_start[i]:clip_start[i + 1]``.
        names: (C,) clip names (file stems).
        tags: per clip, see :func:`clip_tags`.
        rest_joints: (24, 3) the body model rest joints the corpus was retargeted for.
    """

    split: str
    fps: float
    body_pose: Float32Array
    root_orient: Float32Array
    root_position: Float32Array
    clip_start: npt.NDArray[np.int64]
    names: tuple[str, ...]
    tags: tuple[Mapping[str, str], ...]
    rest_joints: FloatArray

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, i: int) -> MotionClip:
        a, b = int(self.clip_start[i]), int(self.clip_start[i + 1])
        return MotionClip(
            name=self.names[i],
            tags=self.tags[i],
            fps=self.fps,
            body_pose=self.body_pose[a:b],
            root_orient=self.root_orient[a:b],
            root_position=self.root_position[a:b],
            rest_joints=self.rest_joints,
        )

    def __iter__(self) -> Iterator[MotionClip]:
        return (self[i] for i in range(len(self)))

    @property
    def num_frames(self) -> int:
        return int(self.clip_start[-1])

    def clip_lengths(self) -> npt.NDArray[np.int64]:
        """(C,) frames per clip."""
        return np.diff(self.clip_start)

    def indices(self, **tags: str) -> list[int]:
        """Clips whose tags match all the given values, e.g. ``indices(category="locomotion")``."""
        return [i for i, t in enumerate(self.tags) if all(t.get(k) == v for k, v in tags.items())]

    def subset(self, indices: Iterable[int], split: str | None = None) -> MotionDataset:
        """A new dataset of the given clips (in the given order; the arrays are copied)."""
        return concat_datasets([self], [list(indices)], split or self.split)


def concat_datasets(
    parts: list[MotionDataset], indices: list[list[int]], split: str
) -> MotionDataset:
    """The clips ``indices[k]`` of ``parts[k]``, concatenated into one dataset named ``split``
    (every part must have the same fps and rest joints)."""
    if not parts:
        raise InputDataError("concat_datasets needs at least one dataset")
    for p in parts[1:]:
        if p.fps != parts[0].fps or not np.array_equal(p.rest_joints, parts[0].rest_joints):
            raise InputDataError(f"cannot concatenate {p.split} with {parts[0].split}: "
                                 "different fps or rest joints")  # fmt: skip
    rows = [np.arange(p.clip_start[i], p.clip_start[i + 1]) for p, idx in zip(parts, indices,
            strict=True) for i in idx]  # fmt: skip
    srcs = [p for p, idx in zip(parts, indices, strict=True) for _ in idx]
    lengths = [len(r) for r in rows]

    def cat(attr: str, shape: tuple[int, ...]) -> Float32Array:
        return _concat([getattr(p, attr)[r] for p, r in zip(srcs, rows, strict=True)], shape)

    return MotionDataset(
        split=split,
        fps=parts[0].fps,
        body_pose=cat("body_pose", (23, 3)),
        root_orient=cat("root_orient", (3,)),
        root_position=cat("root_position", (3,)),
        clip_start=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        names=tuple(p.names[i] for p, idx in zip(parts, indices, strict=True) for i in idx),
        tags=tuple(p.tags[i] for p, idx in zip(parts, indices, strict=True) for i in idx),
        rest_joints=parts[0].rest_joints,
    )


def corpus_dir(cache: Path | None = None) -> Path:
    """Where the built splits live: ``<cache>/corpus/bandai-namco-v<CORPUS_VERSION>``."""
    return (cache or cache_dir()) / "corpus" / f"bandai-namco-v{CORPUS_VERSION}"


def load_split(
    name: str, cache: Path | None = None, scheme: str = "file", held_out: HeldOutKinds | None = None
) -> MotionDataset:
    """Load one split of the cached corpus.

    Args:
        name: "train", "val" or "test"; with ``scheme="kinds"`` also "heldout".
        cache: cache root (default :func:`cache_dir`).
        scheme: :data:`SPLIT_SCHEMES`: ``file`` (the stored split) or ``kinds`` (the stored
            split without the held-out kinds; "heldout" = those clips of all three splits, in
            train, val, test order).
        held_out: the kinds for ``scheme="kinds"`` (default :data:`HELD_OUT_KINDS`).

    Raises:
        InputDataError: unknown split name or scheme, or the corpus has not been built yet (the
            message says to run ``glamr make-corpus``).
    """
    if scheme not in SPLIT_SCHEMES:
        raise InputDataError(f"unknown split scheme {scheme!r}: use one of "
                             f"{', '.join(SPLIT_SCHEMES)}")  # fmt: skip
    if scheme == "kinds":
        kinds = held_out or HELD_OUT_KINDS
        if name == "heldout":
            parts = [load_split(s, cache) for s in SPLITS]
            idx = [[i for i, t in enumerate(p.tags) if kinds.holds_out(t)] for p in parts]
            return concat_datasets(parts, idx, "heldout")
        ds = load_split(name, cache)
        keep = [i for i, t in enumerate(ds.tags) if not kinds.holds_out(t)]
        return ds.subset(keep, f"{name}-kinds")
    if name not in SPLITS:
        raise InputDataError(f"unknown split {name!r}: use one of {', '.join(SPLITS)}")
    path = corpus_dir(cache) / f"{name}.npz"
    if not path.is_file():
        raise InputDataError(
            f"motion corpus split {path} not found: run `glamr make-corpus` first "
            "(or set GLAMR_CACHE_DIR to the cache that holds it)"
        )
    with np.load(path) as z:
        tag_keys = [str(k) for k in z["tag_keys"]]
        return MotionDataset(
            split=name,
            fps=float(z["fps"]),
            body_pose=z["body_pose"],
            root_orient=z["root_orient"],
            root_position=z["root_position"],
            clip_start=z["clip_start"].astype(np.int64),
            names=tuple(str(n) for n in z["names"]),
            tags=tuple(
                {k: str(v) for k, v in zip(tag_keys, row, strict=True)} for row in z["tag_values"]
            ),
            rest_joints=z["rest_joints"].astype(np.float64),
        )


def extract_archive(archive: Path, dest: Path) -> list[Path]:
    """Unpack the BVH archive into ``dest`` once (a marker records which archive); .bvh paths.

    Raises:
        InputDataError: the archive cannot be read.
    """
    marker = dest / ".extracted.json"
    stat = archive.stat()
    key = {"archive": archive.name, "size": stat.st_size, "mtime": int(stat.st_mtime)}
    if not (marker.is_file() and json.loads(marker.read_text()) == key):
        dest.mkdir(parents=True, exist_ok=True)
        try:
            with tarfile.open(archive, "r:*") as tar:
                tar.extractall(dest, filter="data")
        except (OSError, tarfile.TarError) as err:
            raise InputDataError(
                f"cannot unpack {archive}: {err}; check the file against the sha256 in "
                f"shared/data/README.md, or delete {dest} and retry"
            ) from err
        marker.write_text(json.dumps(key))
    return sorted(dest.rglob("*.bvh"), key=lambda p: p.name)


@dataclass
class _SplitBuffer:
    body_pose: list[Float32Array] = field(default_factory=list)
    root_orient: list[Float32Array] = field(default_factory=list)
    root_position: list[Float32Array] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    tags: list[dict[str, str]] = field(default_factory=list)


def _concat(parts: list[Float32Array], shape: tuple[int, ...]) -> Float32Array:
    return np.concatenate(parts) if parts else np.zeros((0, *shape), np.float32)


def _save_split(path: Path, buf: _SplitBuffer, rest_joints: FloatArray, fps: float) -> None:
    start = np.concatenate([[0], np.cumsum([len(b) for b in buf.body_pose])]).astype(np.int64)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(
        tmp,
        body_pose=_concat(buf.body_pose, (23, 3)),
        root_orient=_concat(buf.root_orient, (3,)),
        root_position=_concat(buf.root_position, (3,)),
        clip_start=start,
        names=np.array(buf.names, dtype=str),
        tag_keys=np.array(_TAG_KEYS),
        tag_values=np.array([[t[k] for k in _TAG_KEYS] for t in buf.tags], dtype=str).reshape(
            -1, len(_TAG_KEYS)
        ),
        rest_joints=rest_joints,
        fps=np.float64(fps),
    )
    tmp.replace(path)


def split_stats(ds: MotionDataset) -> dict[str, float]:
    """Clips, frames, minutes, locomotion clips/minutes and locomotion root travel (m)."""
    lengths = ds.clip_lengths()
    loco = ds.indices(category="locomotion")
    travel = sum(
        float(np.linalg.norm(np.diff(ds[i].root_position[:, :2], axis=0), axis=1).sum())
        for i in loco
    )
    return {
        "clips": len(ds),
        "frames": ds.num_frames,
        "minutes": ds.num_frames / ds.fps / 60.0,
        "locomotion_clips": len(loco),
        "locomotion_minutes": float(lengths[loco].sum()) / ds.fps / 60.0 if loco else 0.0,
        "locomotion_travel_m": travel,
    }


def build_corpus(
    cache: Path | None = None,
    *,
    archive: Path | None = None,
    rest_joints: FloatArray | None = None,
    force: bool = False,
    limit: int | None = None,
    progress: bool = True,
) -> dict[str, object]:
    """Unpack, parse, retarget and store the Bandai corpus as train/val/test npz files.

    Quick when run again: nothing is redone while the stored metadata matches (corpus
    version, archive, body model rest joints, ``limit``, split bounds).

    Args:
        cache: cache root (default :func:`cache_dir`).
        archive: the BVH archive (default the shared data file :data:`ARCHIVE_RELATIVE`).
        rest_joints: (24, 3) body model rest joints (default :func:`default_rest_joints`).
        force: rebuild even when the metadata matches.
        limit: only the first ``limit`` files (by name), for quick checks.
        progress: show a progress bar on stderr.

    Returns:
        The metadata stored in ``meta.json`` (per-split statistics and timings), plus
        ``"rebuilt"``: whether anything was done.
    """
    cache = cache or cache_dir()
    archive = archive or data_file(ARCHIVE_RELATIVE)
    rest = default_rest_joints() if rest_joints is None else np.asarray(rest_joints, np.float64)
    out = corpus_dir(cache)
    meta_path = out / "meta.json"
    key = {
        "version": CORPUS_VERSION,
        "archive": archive.name,
        "archive_size": archive.stat().st_size,
        "mapping": BANDAI_MAPPING.name,
        "rest_joints_sha1": hashlib.sha1(np.asarray(rest, np.float64).tobytes()).hexdigest(),
        "limit": limit,
        "split_bounds": list(SPLIT_BOUNDS),
    }
    if not force and meta_path.is_file():
        stored: dict[str, object] = json.loads(meta_path.read_text())
        if stored.get("key") == key and all((out / f"{s}.npz").is_file() for s in SPLITS):
            stored["rebuilt"] = False
            return stored

    t0 = time.perf_counter()
    files = extract_archive(archive, cache / "bandai-namco")
    if limit is not None:
        files = files[:limit]
    t_extract = time.perf_counter() - t0

    buffers = {s: _SplitBuffer() for s in SPLITS}
    t1 = time.perf_counter()
    iterator: Iterable[Path] = files
    if progress:
        from tqdm import tqdm

        iterator = tqdm(files, desc="make-corpus", unit="file", mininterval=0.5)
    for path in iterator:
        motion = retarget(read_bvh(path), BANDAI_MAPPING, rest)
        buf = buffers[split_of(path.name)]
        buf.body_pose.append(motion.body_pose.astype(np.float32))
        buf.root_orient.append(motion.root_orient.astype(np.float32))
        buf.root_position.append(motion.root_position.astype(np.float32))
        buf.names.append(path.stem)
        buf.tags.append(clip_tags(path.name))
    t_retarget = time.perf_counter() - t1

    out.mkdir(parents=True, exist_ok=True)
    for s in SPLITS:
        _save_split(out / f"{s}.npz", buffers[s], rest, INTERNAL_FPS)
    meta: dict[str, object] = {
        "key": key,
        "files": len(files),
        "seconds_extract": round(t_extract, 2),
        "seconds_parse_retarget": round(t_retarget, 2),
        "seconds_total": round(time.perf_counter() - t0, 2),
        "splits": {s: split_stats(load_split(s, cache)) for s in SPLITS},
        "licence": "CC BY-NC 4.0, Bandai Namco Research Inc. (see docs/corpus.md)",
    }
    meta_path.write_text(json.dumps(meta, indent=2))
    meta["rebuilt"] = True
    return meta
