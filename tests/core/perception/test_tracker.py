"""Tracker association and re-identification on synthetic boxes."""

from __future__ import annotations

import numpy as np
import pytest

from glamr_core.errors import ConfigError
from glamr_core.perception.tracker import (
    Detection,
    Tracker,
    TrackerConfig,
    iou_matrix,
    similarity,
)


def _feat(colour: int, n: int = 16) -> np.ndarray:
    f = np.full(n, 0.02)
    f[colour] = 1.0
    return f / f.sum()


def _box(cx: float, cy: float, h: float = 100.0) -> np.ndarray:
    return np.array([cx - 0.2 * h, cy - h / 2, cx + 0.2 * h, cy + h / 2])


def _ids(tracks: list) -> dict[str, bool]:  # type: ignore[type-arg]
    return {t.track_id: t.visible for t in tracks}


def test_iou_matrix_known_values() -> None:
    a = np.array([[0, 0, 10, 10]], float)
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]], float)
    assert np.allclose(iou_matrix(a, b), [[1.0, 50 / 150, 0.0]])


def test_two_crossing_people_keep_ids() -> None:
    """Two people walk towards each other and cross; appearance keeps them apart."""
    tr = Tracker()
    ids_by_colour: dict[int, str] = {}
    for f in range(40):
        x1, x2 = 100 + 10 * f, 500 - 10 * f
        dets = [
            Detection(_box(x1, 200), 0.9, _feat(1), 0),
            Detection(_box(x2, 205), 0.9, _feat(7), 1),
        ]
        out = tr.update(dets, f * 0.1)
        for t in out:
            if t.visible:
                colour = 1 if t.payload_index == 0 else 7
                ids_by_colour.setdefault(colour, t.track_id)
                assert ids_by_colour[colour] == t.track_id, f"identity switch at frame {f}"
    assert len(ids_by_colour) == 2


def test_tentative_track_needs_min_hits_and_no_id_burnt() -> None:
    tr = Tracker(TrackerConfig(min_hits=2))
    out = tr.update([Detection(_box(500, 100), 0.9, _feat(5), 0)], 0.0)
    assert [t.track_id for t in out] == ["0"]  # first frame: confirmed at once (ByteTrack)
    assert [t.track_id for t in tr.update([Detection(_box(100, 100), 0.9, _feat(2), 0)], 0.1)] == [
        "0"
    ]
    assert [t.track_id for t in tr.update([], 0.2)] == ["0"]  # the one-frame blip died, no id
    tr.update([Detection(_box(300, 100), 0.9, _feat(2), 0)], 0.3)
    out = tr.update([Detection(_box(305, 100), 0.9, _feat(2), 0)], 0.4)
    assert sorted(t.track_id for t in out) == ["0", "1"]


def test_confirmed_detection_starts_a_track_with_an_id_at_once() -> None:
    tr = Tracker(TrackerConfig(min_hits=3))
    tr.update([Detection(_box(500, 100), 0.9, _feat(5), 0)], 0.0)
    plain = Detection(_box(100, 100), 0.9, _feat(2), 0)
    sure = Detection(_box(300, 100), 0.9, _feat(7), 1, confirmed=True)
    out = tr.update([Detection(_box(502, 100), 0.9, _feat(5), 0), plain, sure], 0.1)
    assert {t.track_id: t.payload_index for t in out if t.visible} == {"0": 0, "1": 1}
    assert len(tr.tracks) == 3  # the plain one is still tentative (no id)
    # a confirmed detection next to a lost track that it matches takes that track's id
    tr.update([Detection(_box(504, 100), 0.9, _feat(5), 0)], 0.2)  # "1" lost
    out = tr.update([Detection(_box(310, 100), 0.9, _feat(7), 0, confirmed=True)], 1.0)
    assert "1" in {t.track_id for t in out if t.visible}


def test_reid_after_gap_keeps_id_and_reports_invisible() -> None:
    """A person walks, is occluded for 2 s (20 frames), reappears further on: same id."""
    tr = Tracker(TrackerConfig(max_lost_s=5.0))
    seen_ids = set()
    for f in range(60):
        x = 100 + 8 * f
        dets = [] if 20 <= f < 40 else [Detection(_box(x, 300), 0.9, _feat(3), 0)]
        out = tr.update(dets, f * 0.1)
        if f >= 2:
            assert len(out) == 1
            seen_ids.add(out[0].track_id)
            assert out[0].visible == (not 20 <= f < 40)
    assert seen_ids == {"0"}


def test_different_person_after_gap_gets_new_id() -> None:
    tr = Tracker()
    for f in range(10):
        tr.update([Detection(_box(100 + 8 * f, 300), 0.9, _feat(3), 0)], f * 0.1)
    for f in range(10, 30):
        tr.update([], f * 0.1)
    ids = set()
    for f in range(30, 35):
        out = tr.update([Detection(_box(260 + 8 * (f - 30), 300), 0.9, _feat(12), 0)], f * 0.1)
        ids |= {t.track_id for t in out if t.visible}
    assert ids == {"1"}


def test_lost_track_forgotten_after_max_lost() -> None:
    tr = Tracker(TrackerConfig(max_lost_s=1.0))
    for f in range(5):
        tr.update([Detection(_box(100, 300), 0.9, _feat(3), 0)], f * 0.1)
    out = tr.update([], 1.0)
    assert _ids(out) == {"0": False}
    assert tr.update([], 1.6) == []
    for f in range(17, 20):
        out = tr.update([Detection(_box(100, 300), 0.9, _feat(3), 0)], f * 0.1)
    assert {t.track_id for t in out} == {"1"}


def test_low_score_detection_keeps_track_alive() -> None:
    """ByteTrack's second stage: a low-score detection still extends an active track."""
    tr = Tracker()
    for f in range(5):
        tr.update([Detection(_box(100 + 5 * f, 300), 0.9, _feat(3), 0)], f * 0.1)
    out = tr.update([Detection(_box(125, 300), 0.4, _feat(3), 0)], 0.5)
    assert _ids(out) == {"0": True}
    out = tr.update([Detection(_box(600, 300), 0.4, _feat(3), 0)], 0.6)
    assert _ids(out) == {"0": False}  # too far: low scores never start or jump tracks


def test_similarity_and_config_validation() -> None:
    assert similarity(_feat(1), _feat(1)) == pytest.approx(1.0)
    assert similarity(_feat(1), _feat(9)) < 0.5
    with pytest.raises(ConfigError):
        TrackerConfig(low_score=0.9, high_score=0.5)


def test_late_reid_when_the_first_sighting_fails_the_gates() -> None:
    """Back from an occlusion half hidden (box too small for re-id), then whole: the new
    tentative track takes the lost track's id when it is confirmed."""
    tr = Tracker()
    for f in range(10):
        tr.update([Detection(_box(100 + 8 * f, 300), 0.9, _feat(3), 0)], f * 0.1)
    for f in range(10, 20):
        assert {t.track_id: t.visible for t in tr.update([], f * 0.1)} == {"0": False}
    small = _box(180 + 8 * 10, 320, h=50.0)
    out = tr.update([Detection(small, 0.9, _feat(3), 0)], 2.0)
    assert {t.track_id: t.visible for t in out} == {"0": False}  # tentative, still lost
    out = tr.update([Detection(_box(188 + 8 * 10, 300), 0.9, _feat(3), 0)], 2.1)
    assert {t.track_id: t.visible for t in out} == {"0": True}
    assert len(tr.tracks) == 1
