"""The motion corpus: BVH skeletons retargeted to SMPL-24, cached as a fixed train/val/test split.

- :mod:`~glamr_core.corpus.mappings`: how a BVH skeleton maps onto SMPL-24
  (:class:`SkeletonMapping`, :data:`BANDAI_MAPPING`, :data:`CMU_MAPPING`, :data:`MAPPINGS`);
- :mod:`~glamr_core.corpus.retargeting`: :func:`retarget` (the method is in that module's
  docstring) and its error measures;
- :mod:`~glamr_core.corpus.dataset`: the cached Bandai Namco Research Motion Dataset 1 + 2
  (CC BY-NC 4.0) split by file name hash into train / val / test (80 / 10 / 10 %):
  :func:`build_corpus`, :func:`load_split`, :class:`MotionDataset`, :class:`MotionClip`;
- :mod:`~glamr_core.corpus.cli`: ``glamr make-corpus``.

The names below are re-exported so that ``from glamr_core.corpus import load_split`` keeps
working; see docs/corpus.md.
"""

from glamr_core.corpus.dataset import (
    ARCHIVE_RELATIVE,
    CORPUS_VERSION,
    HELD_OUT_KINDS,
    LOCOMOTION_CONTENTS,
    PERFORMERS,
    SPLIT_BOUNDS,
    SPLIT_SCHEMES,
    SPLITS,
    HeldOutKinds,
    MotionClip,
    MotionDataset,
    build_corpus,
    cache_dir,
    clip_tags,
    concat_datasets,
    corpus_dir,
    default_rest_joints,
    extract_archive,
    load_split,
    performer_of,
    split_of,
    split_stats,
)
from glamr_core.corpus.mappings import BANDAI_MAPPING, CMU_MAPPING, MAPPINGS, SkeletonMapping
from glamr_core.corpus.retargeting import (
    RetargetedMotion,
    bone_direction_error,
    measure_retargeting,
    retarget,
    retargeting_error,
)

__all__ = [
    "ARCHIVE_RELATIVE",
    "BANDAI_MAPPING",
    "CMU_MAPPING",
    "CORPUS_VERSION",
    "HELD_OUT_KINDS",
    "LOCOMOTION_CONTENTS",
    "MAPPINGS",
    "PERFORMERS",
    "SPLITS",
    "SPLIT_BOUNDS",
    "SPLIT_SCHEMES",
    "HeldOutKinds",
    "MotionClip",
    "MotionDataset",
    "RetargetedMotion",
    "SkeletonMapping",
    "bone_direction_error",
    "build_corpus",
    "cache_dir",
    "clip_tags",
    "concat_datasets",
    "corpus_dir",
    "default_rest_joints",
    "extract_archive",
    "load_split",
    "measure_retargeting",
    "performer_of",
    "retarget",
    "retargeting_error",
    "split_of",
    "split_stats",
]
