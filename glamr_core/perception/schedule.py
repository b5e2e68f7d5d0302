"""Stage I's schedule: which parts of the frame the searches for new people visit, and when.

Stage I keeps every frame's cost about the same by spreading its searches for new people:

- the coarse detector covers the frame in ``coarse_every`` vertical strips, one per frame, the
  two border strips (where people enter the view) ``border_visits`` times per cycle
  (:func:`strip_order`, :meth:`Schedule.next_strip`);
- BlazePose's detector visits one square tile along the bottom edge per frame
  (:func:`edge_tiles`, :meth:`Schedule.next_tile`), the corner tiles more often, but only when
  the frame's nominal cost, priced by :class:`WorkCosts`, leaves room
  (:meth:`Schedule.tile_affordable`).

The price is a model, not a clock, so a run stays reproducible: the same input gives the same
visits on any machine. The settings are :class:`~glamr_core.perception.stage1.Stage1Config`'s
(any object with the attributes of :class:`ScheduleSettings`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from glamr_core.errors import ConfigError


@dataclass(frozen=True)
class WorkCosts:
    """Nominal CPU ms of Stage I's units of work (one thread), for budgeting optional work.

    Least-squares fit of the frame CPU time to the counts in ``Stage1.work`` over vtest.avi
    (795 frames, edge tiles on every frame) and the demo bag (200 frames) on the 2-core
    development machine: landmark 12.1, detector 13.9, HOG 0.128 per 1000 px, 1.6 per person,
    6.1 per frame (median absolute residual 7 ms per frame; docs/stage1.md; refit with
    ``python -m glamr_core.perception.bench --fit-costs RUN.json ...``). The person term
    is 3.0 here, between the fits on the two inputs alone (1.3 and 4.0).

    Attributes:
        frame_ms: per frame (colour conversion, tracker, bookkeeping).
        landmark_ms: one landmark-model run.
        detector_ms: one BlazePose detector run.
        hog_ms_per_kpx: the coarse detector, per 1000 px of its padded, resized image.
        person_ms: per person reported (appearance feature, tracker, camera-frame SMPL).
        tile_landmark_share: fraction of tile visits that also run the landmark model.
    """

    frame_ms: float = 6.0
    landmark_ms: float = 12.0
    detector_ms: float = 14.0
    hog_ms_per_kpx: float = 0.13
    person_ms: float = 3.0
    tile_landmark_share: float = 0.3

    def __post_init__(self) -> None:
        vals = (self.frame_ms, self.landmark_ms, self.detector_ms, self.hog_ms_per_kpx,
                self.person_ms, self.tile_landmark_share)  # fmt: skip
        if not all(math.isfinite(v) and v >= 0 for v in vals):
            raise ConfigError(f"WorkCosts must be finite and >= 0, got {self}")

    def price(self, work: dict[str, float], people: int) -> float:
        """Nominal ms of ``work`` (``Stage1.work``'s counts) plus ``people`` reported."""
        return (
            self.frame_ms
            + self.landmark_ms * work["landmark"]
            + self.detector_ms * work["detector"]
            + self.hog_ms_per_kpx * work["hog_kpx"]
            + self.person_ms * people
        )

    @property
    def tile_ms(self) -> float:
        """Expected nominal ms of one edge-tile visit."""
        return self.detector_ms + self.tile_landmark_share * self.landmark_ms


def strip_order(n: int, border_visits: int) -> list[int]:
    """One cycle of the coarse detector's strips 0..n-1 (left to right): the two border strips
    ``border_visits`` times each, evenly spaced, the others once. n=6, 2 visits:
    [0, 1, 5, 2, 0, 3, 5, 4] (borders every 4 frames, the centre every 8)."""
    if n < 3 or border_visits <= 1:
        return list(range(n))
    length = n - 2 + 2 * border_visits
    slots: list[int | None] = [None] * length
    for j in range(border_visits):
        slots[j * length // border_visits] = 0
        slots[(2 * j + 1) * length // (2 * border_visits)] = n - 1
    centre = iter(range(1, n - 1))
    return [next(centre) if s is None else s for s in slots]


def edge_tiles(width: int, height: int, side_frac: float) -> list[tuple[float, float, float]]:
    """Square tiles (centre x, centre y, side) px along the bottom edge of a width x height
    image, side ``side_frac`` x height, as few as cover the width, evenly overlapping."""
    side = side_frac * height
    n = max(1, math.ceil(width / side))
    xs = [side / 2] if n == 1 else [side / 2 + i * (width - side) / (n - 1) for i in range(n)]
    return [(x, height - side / 2, side) for x in xs]


class ScheduleSettings(Protocol):
    """The settings the schedule reads (Stage1Config's fields of the same names)."""

    @property
    def coarse_every(self) -> int: ...
    @property
    def border_visits(self) -> int: ...
    @property
    def strip_overlap(self) -> int: ...
    @property
    def edge_tile_side(self) -> float: ...
    @property
    def edge_tile_budget_ms(self) -> float: ...
    @property
    def work_costs(self) -> WorkCosts: ...


class Schedule:
    """Where the next strip and the next edge tile are: one counter each, advanced per visit.

    The settings are passed to each call (not kept), so that a caller that swaps its config
    between frames gets the new one at once.
    """

    def __init__(self) -> None:
        self.strip_k = 0  # next entry of the strip schedule
        self.tile_k = 0  # next entry of the edge-tile schedule

    @staticmethod
    def strip_cycle(c: ScheduleSettings) -> int:
        """Frames in one cycle of the strips (each place searched at least once)."""
        return len(strip_order(c.coarse_every, c.border_visits))

    def next_strip(self, c: ScheduleSettings, width: int) -> tuple[int, int]:
        """Columns [x0, x1) of this frame's coarse-detector strip, and advance."""
        order = strip_order(c.coarse_every, c.border_visits)
        k = order[self.strip_k % len(order)]
        step = width / c.coarse_every
        x0 = max(0, int(k * step) - c.strip_overlap)
        x1 = min(width, int((k + 1) * step) + c.strip_overlap)
        self.strip_k += 1
        return x0, x1

    def next_tile(
        self, c: ScheduleSettings, width: int, height: int
    ) -> tuple[float, float, float, int]:
        """This visit's edge tile (centre x, centre y, side) px and the number of visits in one
        cycle of the tiles, and advance."""
        tiles = edge_tiles(width, height, c.edge_tile_side)
        order = strip_order(len(tiles), c.border_visits)  # the corners more often
        cx, cy, side = tiles[order[self.tile_k % len(order)]]
        self.tile_k += 1
        return cx, cy, side, len(order)

    @staticmethod
    def tile_affordable(c: ScheduleSettings, work: dict[str, float], people: int) -> bool:
        """The edge-tile gate (``edge_tile_budget_ms``): with ``people`` found so far and this
        frame's ``work`` so far (``Stage1.work``), would a tile visit keep the frame's nominal
        cost (``work_costs``) within budget? With nobody found it always runs: no one's cost
        rises, and in an empty view a person walking in from below is found by nothing else."""
        if c.edge_tile_budget_ms <= 0 or people == 0:
            return True
        w = c.work_costs
        return w.price(work, people) + w.tile_ms <= c.edge_tile_budget_ms * people
