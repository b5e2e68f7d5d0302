"""The held-out-kinds split scheme (glamr_core.corpus: ``load_split(..., scheme="kinds")``):
no clip of a held-out kind reaches the training splits, the split is deterministic and
complete, the performers are the BVH rigs, and the held-out suite draws only held-out clips."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

import glamr_core.corpus.dataset as D
from glamr_core import corpus as C
from glamr_core.errors import ConfigError, InputDataError
from glamr_core.paths import data_dir
from glamr_core.synth.suite import HELDOUT_SUITE, suite_pool, suite_specs
from glamr_core.training.train import TrainConfig

NAMES = (
    "dataset-1_walk_normal_001", "dataset-1_walk-back_happy_001", "dataset-1_dash_sad_001",
    "dataset-1_walk_tired_001", "dataset-1_bow_old_001", "dataset-2_walk_exhausted_004",
    "dataset-2_run_feminine_002", "dataset-2_wave-left-hand_youthful_010",
    "dataset-2_walk_normal_003", "dataset-2_run_active_007",
    "dataset-2_walk-turn-left_masculine_001",
    "dataset-2_raise-up-both-hands_elderly_012",
)  # fmt: skip
HELD = {NAMES[i] for i in (1, 2, 3, 5, 6, 7)}


def _tiny_cache(tmp: Path) -> Path:
    """A cache with the clips of NAMES in the splits split_of gives them (3 frames each, the
    frame values encode the clip's index)."""
    out = D.corpus_dir(tmp)
    out.mkdir(parents=True)
    bufs = {s: D._SplitBuffer() for s in C.SPLITS}
    for i, n in enumerate(NAMES):
        b = bufs[C.split_of(n)]
        b.body_pose.append(np.full((3, 23, 3), i, np.float32))
        b.root_orient.append(np.full((3, 3), i, np.float32))
        b.root_position.append(np.full((3, 3), i, np.float32))
        b.names.append(n)
        b.tags.append(C.clip_tags(n))
    for s in C.SPLITS:
        D._save_split(out / f"{s}.npz", bufs[s], np.zeros((24, 3)), 30.0)
    return tmp


def test_kinds_scheme_holds_out_whole_kinds(tmp_path: Path) -> None:
    cache = _tiny_cache(tmp_path)
    kept = {s: C.load_split(s, cache, scheme="kinds") for s in C.SPLITS}
    held = C.load_split("heldout", cache, scheme="kinds")
    assert set(held.names) == HELD
    for s, ds in kept.items():
        assert not set(ds.names) & HELD
        assert set(ds.names) == set(C.load_split(s, cache).names) - HELD
        assert ds.split == f"{s}-kinds"
        for tags in ds.tags:
            assert tags["content"] not in C.HELD_OUT_KINDS.contents
            assert tags["style"] not in C.HELD_OUT_KINDS.styles
            assert C.performer_of(tags) not in C.HELD_OUT_KINDS.performers
    # together they are the whole corpus, each clip once, with its own frames
    names = [n for ds in [*kept.values(), held] for n in ds.names]
    assert sorted(names) == sorted(NAMES)
    for ds in [*kept.values(), held]:
        for clip in ds:
            i = NAMES.index(clip.name)
            assert clip.num_frames == 3 and np.all(clip.body_pose == i)
            assert np.all(clip.root_position == i) and np.all(clip.root_orient == i)
    # deterministic: the same again
    again = C.load_split("heldout", cache, scheme="kinds")
    assert again.names == held.names and np.array_equal(again.body_pose, held.body_pose)


def test_held_out_reasons_and_performers() -> None:
    k = C.HELD_OUT_KINDS
    assert k.reasons(C.clip_tags("dataset-1_walk-back_tired_001")) == [
        "content=walk-back", "style=tired"]  # fmt: skip
    assert k.reasons(C.clip_tags("dataset-2_run_youthful_001")) == [
        "performer=d2-rig-cb32cfc2"]  # fmt: skip
    assert not k.holds_out(C.clip_tags("dataset-2_walk_normal_001"))
    assert C.performer_of(C.clip_tags("dataset-1_walk_normal_001")) == "unknown"
    assert C.performer_of({"dataset": "dataset-2", "style": "masculine"}) == "d2-rig-6897c6c9"


def test_unknown_scheme_and_split_are_errors(tmp_path: Path) -> None:
    cache = _tiny_cache(tmp_path)
    with pytest.raises(InputDataError, match="scheme"):
        C.load_split("train", cache, scheme="actors")
    with pytest.raises(InputDataError, match="unknown split"):
        C.load_split("heldout", cache)  # only the kinds scheme has it
    with pytest.raises(ConfigError, match="split scheme"):
        TrainConfig(model="infiller", out=tmp_path, split_scheme="nope")


ARCHIVE_DIR = Path(C.cache_dir()) / "bandai-namco"


def test_performers_are_the_bvh_rigs() -> None:
    """PERFORMERS agrees with the bone offsets of every unpacked file's HIERARCHY."""
    files = sorted(ARCHIVE_DIR.rglob("*.bvh"))
    if len(files) < 3000:
        pytest.skip(f"unpacked corpus not found in {ARCHIVE_DIR} (glamr make-corpus)")
    seen: dict[tuple[str, str], set[str]] = {}
    for f in files:
        with f.open() as fh:
            head = fh.read(6000).split("MOTION")[0]
        offs = re.findall(r"OFFSET\s+(\S+)\s+(\S+)\s+(\S+)", head)
        rig = hashlib.sha1(str(offs).encode()).hexdigest()[:8]
        t = C.clip_tags(f.name)
        seen.setdefault((t["dataset"], t["style"]), set()).add(rig)
    for (ds, style), rigs in seen.items():
        p = C.performer_of({"dataset": ds, "style": style})
        if p == "unknown":
            assert (ds, style) == ("dataset-1", "normal") and len(rigs) > 1
        else:
            assert rigs == {p.rsplit("-", 1)[1]}, (ds, style)


@pytest.mark.slow
def test_real_corpus_kinds_split_and_heldout_suite_pool() -> None:
    if not (data_dir() / C.ARCHIVE_RELATIVE).is_file():
        pytest.skip("shared Bandai archive not found")
    try:
        train = C.load_split("train", scheme="kinds")
    except InputDataError as err:
        pytest.skip(f"corpus not built: {err}")
    held = C.load_split("heldout", scheme="kinds")
    assert not set(train.names) & set(held.names)
    assert not any(C.HELD_OUT_KINDS.holds_out(t) for t in train.tags)
    assert all(C.HELD_OUT_KINDS.holds_out(t) for t in held.tags)
    assert held.num_frames == 170_152 and len(held) == 1199
    contents = {t["content"] for t in held.tags}
    assert {"walk-back", "dash", "run", "walk"} <= contents
    pool = suite_pool(HELDOUT_SUITE, build=False)
    assert {c.name for c in pool.clips} <= set(held.names)
    assert "scheme kinds" in pool.source


def test_heldout_suite_is_v2_plus_a_new_camera_path() -> None:
    v2 = suite_specs(version="glamr-synth-v2")
    ho = suite_specs(version=HELDOUT_SUITE)
    assert ho[: len(v2)] == v2 and [s.name for s in ho[len(v2):]] == ["orbit_high_1p"]
    assert ho[-1].camera.kind == "orbit" and ho[-1].camera.height > max(
        s.camera.height for s in v2)  # fmt: skip
