"""Stage I's coarse-search schedule and its 'already found' test (no model files needed)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from glamr_core.perception.schedule import edge_tiles, strip_order
from glamr_core.perception.stage1 import Stage1Config, _covered
from glamr_core.perception.tracker import iou_matrix


@pytest.mark.parametrize("n", [3, 4, 6, 8])
@pytest.mark.parametrize("visits", [1, 2, 3])
def test_strip_order_visits_borders_more_and_every_strip(n: int, visits: int) -> None:
    order = strip_order(n, visits)
    count = Counter(order)
    assert set(count) == set(range(n))
    v = max(visits, 1)
    assert count[0] == v and count[n - 1] == v
    assert all(count[k] == 1 for k in range(1, n - 1))
    assert len(order) == n - 2 + 2 * v


def test_strip_order_spaces_border_visits_evenly() -> None:
    assert strip_order(6, 1) == [0, 1, 2, 3, 4, 5]
    order = strip_order(6, 2)
    assert order == [0, 1, 5, 2, 0, 3, 5, 4]
    # cyclic gaps between visits of one border strip are equal (4 frames)
    for k in (0, 5):
        at = [i for i, s in enumerate(order) if s == k]
        gaps = np.diff([*at, at[0] + len(order)])
        assert np.all(gaps == 4)


def test_covered_by_centre_and_height_not_only_iou() -> None:
    known = np.array([[100.0, 100.0, 140.0, 200.0]])  # tight person box, 100 px tall
    # a Daimler box on that person, 125 px tall (the person fills 80 %), 70 px wide and a
    # little off-centre, as on vtest: IoU 0.4
    hog = np.array([84.0, 80.0, 154.0, 205.0])
    assert iou_matrix(hog[None], known)[0, 0] < 0.5
    assert _covered(hog, known, 0.8, 0.0) is False  # IoU alone misses it
    assert _covered(hog, known, 0.8, 1.3) is True
    # a smaller person standing behind (box centre inside, half the height): not covered
    behind = np.array([105.0, 120.0, 135.0, 180.0])
    assert _covered(behind, known, 0.8, 1.3) is False
    # the partner of a pair found as one skeleton: centre inside the wide box but off its
    # centre line by 0.2 x its height
    wide = np.array([[100.0, 100.0, 160.0, 200.0]])
    partner = np.array([128.0, 87.0, 178.0, 212.0])
    assert _covered(partner, wide, 0.8, 1.3) is False
    assert _covered(partner - np.array([20.0, 0, 20.0, 0]), wide, 0.8, 1.3) is True
    # a box of the right size next to the person (centre outside): not covered
    beside = hog + np.array([60.0, 0.0, 60.0, 0.0])
    assert _covered(beside, known, 0.8, 1.3) is False


def test_config_rejects_schedules_that_never_search() -> None:
    from glamr_core.errors import ConfigError
    from glamr_core.perception.stage1 import Stage1Config

    for bad in ({"coarse_every": 0}, {"border_visits": 0}, {"search_every": 0}):
        with pytest.raises(ConfigError, match=">= 1"):
            Stage1Config(**bad)  # type: ignore[arg-type]
    assert Stage1Config().border_visits == 2


@pytest.mark.parametrize("size", [(768, 576), (384, 288), (640, 480), (200, 400)])
@pytest.mark.parametrize("frac", [0.3, 0.4, 1.0])
def test_edge_tiles_cover_the_bottom_edge(size: tuple[int, int], frac: float) -> None:
    w, h = size
    tiles = edge_tiles(w, h, frac)
    side = frac * h
    assert all(abs(s - side) < 1e-9 and abs(cy + s / 2 - h) < 1e-9 for _, cy, s in tiles)
    xs = [cx for cx, _, _ in tiles]
    assert abs(xs[0] - side / 2) < 1e-9 and (len(xs) == 1 or abs(xs[-1] + side / 2 - w) < 1e-9)
    covered = np.zeros(w, bool)
    for cx, _, s in tiles:
        covered[max(0, int(cx - s / 2)) : int(np.ceil(cx + s / 2))] = True
    assert covered.all() or side >= w
    assert len(tiles) == max(1, int(np.ceil(w / side)))


def test_config_rejects_bad_edge_tiles() -> None:
    from glamr_core.errors import ConfigError

    with pytest.raises(ConfigError):
        Stage1Config(edge_tiles_every=-1)
    with pytest.raises(ConfigError):
        Stage1Config(edge_tile_side=0.0)


def test_dither_is_small_seeded_and_clipped() -> None:
    from glamr_core.errors import InputDataError
    from glamr_core.perception.video import dither

    frames = [np.zeros((4, 5, 3), np.uint8), np.full((4, 5, 3), 255, np.uint8),
              np.full((40, 50, 3), 100, np.uint8)]  # fmt: skip
    a = list(dither(iter(frames), 7))
    b = list(dither(iter(frames), 7))
    c = list(dither(iter(frames), 8))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[2], c[2])
    assert a[0].min() == 0 and a[1].max() == 255 and all(x.dtype == np.uint8 for x in a)
    d = a[2].astype(int) - 100
    assert d.min() == -1 and d.max() == 1 and abs(d.mean()) < 0.05
    with pytest.raises(InputDataError):
        list(dither(iter(frames), 0, amplitude=-1))


def test_schedule_walks_the_strips_and_tiles_in_strip_order() -> None:
    """Schedule.next_strip / next_tile: one step of strip_order per call, wrapping around; the
    strips overlap by strip_overlap and stay inside the image."""
    from glamr_core.perception.schedule import Schedule

    c = Stage1Config()
    sched = Schedule()
    order = strip_order(c.coarse_every, c.border_visits)
    assert Schedule.strip_cycle(c) == len(order) == 8
    step = 768 / c.coarse_every
    for k in order + order[:2]:
        x0, x1 = sched.next_strip(c, 768)
        assert x0 == max(0, int(k * step) - c.strip_overlap)
        assert x1 == min(768, int((k + 1) * step) + c.strip_overlap)
    assert sched.strip_k == len(order) + 2 and sched.tile_k == 0
    tiles = edge_tiles(768, 576, c.edge_tile_side)
    t_order = strip_order(len(tiles), c.border_visits)
    for k in t_order:
        cx, cy, side, visits = sched.next_tile(c, 768, 576)
        assert (cx, cy, side) == tiles[k] and visits == len(t_order)
