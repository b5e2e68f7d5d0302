"""CSV for analysts: one row per person per frame.

Columns: ``stamp_s`` (source image stamp, seconds, 9 decimals), ``stamp_ns``, ``frame_index``,
``id``, ``observed`` (1 visible, 0 infilled), ``present`` (0 where the person was missing from the
frame and the row holds the previous body), ``confidence``, ``x``, ``y``, ``z`` (pelvis, world,
metres, z up), ``vx``, ``vy``, ``vz``, ``speed`` (m/s: central differences of the pelvis over the
stamps, one-sided at the track's ends, 0 for a one-frame track), ``heading_deg`` (where the body
faces in the ground plane: the twist of the root about world z, glamr_core.geometry.heading;
0 = facing +x, 90 = facing +y, in (-180, 180]). Rows in frame order, then by order of first
appearance.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import numpy.typing as npt

from glamr_core import geometry
from glamr_core.export.run import PersonTrack, RunData

FloatArray = npt.NDArray[np.float64]

COLUMNS = (
    "stamp_s",
    "stamp_ns",
    "frame_index",
    "id",
    "observed",
    "present",
    "confidence",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "speed",
    "heading_deg",
)


def velocities(track: PersonTrack) -> FloatArray:
    """(T, 3) pelvis velocity, m/s (see the module docstring)."""
    p = track.root_position
    if track.num_frames < 2:
        return np.zeros_like(p)
    t = track.stamps_ns.astype(np.float64) / 1e9
    return np.asarray(np.gradient(p, t, axis=0))


def headings_deg(track: PersonTrack) -> FloatArray:
    """(T,) heading, degrees (glamr_core.geometry.heading of the root rotation)."""
    r = geometry.axis_angle_to_matrix(track.root_orient)
    return np.asarray(np.rad2deg(geometry.heading(r)))


def write_csv(run: RunData, people: list[str], path: Path) -> int:
    """Write the table for ``people`` (ids of ``run``); returns the number of rows."""
    rows: list[tuple[int, int, list[object]]] = []
    for order, pid in enumerate(people):
        tr = run.person(pid)
        v = velocities(tr)
        hd = headings_deg(tr)
        for i in range(tr.num_frames):
            s = int(tr.stamps_ns[i])
            x, y, z = (float(c) for c in tr.root_position[i])
            row: list[object] = [
                f"{s // 1_000_000_000}.{s % 1_000_000_000:09d}",
                s,
                int(tr.frame_index[i]),
                pid,
                int(tr.observed[i]),
                int(tr.present[i]),
                f"{tr.confidence[i]:.4f}",
                f"{x:.5f}",
                f"{y:.5f}",
                f"{z:.5f}",
                f"{v[i, 0]:.5f}",
                f"{v[i, 1]:.5f}",
                f"{v[i, 2]:.5f}",
                f"{float(np.linalg.norm(v[i])):.5f}",
                f"{hd[i]:.3f}",
            ]
            rows.append((s, order, row))
    rows.sort(key=lambda r: (r[0], r[1]))
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        w.writerows(r for _, _, r in rows)
    return len(rows)
