"""Where a run's final reprojection error (summary.json's ``reprojection_px``) comes from.

The committed bodies projected through the committed camera, against stage I's 2D keypoints of
the same frame and person (the pairs and joints of glamr_core.figures.reprojection_errors),
split per person-frame into the centroid offset, the size ratio (projected / observed spread)
and what is left after removing both; the offset also as a share of the person's 2D height
(x right, y down), and the median error per track.

Then what stage IV changed against stage I, per person-frame: stage I's own fit (its
camera-frame joints), the committed body moved onto stage I's camera-frame root (what is left is
the body's orientation: the body pose and shape are stage I's), the orientation difference as a
turn about world up and a tilt of the body's up axis, and for people walking (over 0.6 m/s,
committed roots over +-0.5 s) how far each one's facing is from the walking direction. Last, the
error against the better of stage I's labelling and its left / right swap per person-frame: the
single-frame keypoint model reads some people seen from behind as facing the camera, with their
sides swapped, and a body facing the way it walks cannot match those labels.

    python scripts/reprojection_breakdown.py OUT/outputs      # a glamr run's outputs bag
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from glamr_core.bench.pipeline import read_observations
from glamr_core.figures import MIN_CONFIDENCE, SHOULDERS_TO_ANKLES, _observed_pairs, person_errors
from glamr_core.geometry import axis_angle_to_matrix
from glamr_core.keypoints import keypoint_names, smpl_to_keypoints
from glamr_core.synth.bags import read_result_bag
from glamr_core.synth.noise import side_swap
from glamr_core.types import KeypointFormat


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("outputs", type=Path, help="outputs bag of glamr run (OUT/outputs)")
    a = ap.parse_args()
    frames, obs = read_result_bag(a.outputs), read_observations(a.outputs)
    per_track: dict[str, list[float]] = defaultdict(list)
    errs: list[float] = []
    offsets, rel_offsets, scales, resid = [], [], [], []
    for f, o, h, p in _observed_pairs(frames, obs):
        T, K = np.asarray(f.T_world_cam), o.intrinsics
        fmt = KeypointFormat(p.keypoint_format)
        names = keypoint_names(fmt)
        idx = [names.index(n) for n in SHOULDERS_TO_ANKLES if n in names]
        kp = np.asarray(smpl_to_keypoints(fmt, np.asarray(h.joints)))[idx]
        xc = (kp - T[:3, 3]) @ T[:3, :3]
        z = xc[:, 2]
        det = np.asarray(p.keypoints_2d)[idx]
        ok = (det[:, 2] >= MIN_CONFIDENCE) & (z > 1e-6)
        if ok.sum() < 3:
            continue
        uv = np.stack([K.fx * xc[ok, 0] / z[ok] + K.cx, K.fy * xc[ok, 1] / z[ok] + K.cy], 1)
        d = det[ok, :2]
        e = np.hypot(*(uv - d).T)
        errs += list(e)
        per_track[h.track_id] += list(e)
        off = (uv - d).mean(0)
        offsets.append(float(np.hypot(*off)))
        rel_offsets.append(off / max(float(np.ptp(d[:, 1])), 1.0))
        su = np.linalg.norm(uv - uv.mean(0), axis=1).mean()
        sd = np.linalg.norm(d - d.mean(0), axis=1).mean()
        scales.append(su / max(sd, 1e-6))
        r = (uv - uv.mean(0)) * (sd / max(su, 1e-6)) - (d - d.mean(0))
        resid += list(np.hypot(*r.T))
    if not errs:
        print("no observed person-frame with keypoints")
        return 1
    err, rel = np.asarray(errs), np.asarray(rel_offsets)
    print(f"reprojection px, median / p90: {np.median(err):.2f} / {np.percentile(err, 90):.2f}"
          f" ({len(err)} keypoints)")
    print(f"centroid offset px, median / p90: {np.median(offsets):.2f} / "
          f"{np.percentile(offsets, 90):.2f}")
    print(f"offset / 2D height (x, y; y down), mean {np.round(rel.mean(0), 3)}, median "
          f"{np.round(np.median(rel, 0), 3)}")
    print(f"size ratio projected / observed, median {np.median(scales):.3f}, p10 / p90 "
          f"{np.round(np.percentile(scales, [10, 90]), 3)}")
    print(f"left after offset and size, median px: {np.median(resid):.2f}")
    print("track, keypoints, median px:")
    for t, e in sorted(per_track.items(), key=lambda x: -len(x[1])):
        print(f"  {t} {len(e)} {np.median(e):.2f}")
    orientation_breakdown(frames, obs)
    return 0


def _pct(x: list[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(x, np.float64), q))


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-12)
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def orientation_breakdown(frames: list, obs: list) -> None:  # type: ignore[type-arg]
    """The second part of the module doc, printed."""
    roots: dict[str, dict[int, np.ndarray]] = defaultdict(dict)
    for f in frames:
        for h in f.humans:
            roots[h.track_id][f.frame_index] = np.asarray(h.root_position, np.float64)
    stamps = [f.stamp_ns for f in frames]
    fps = 1e9 / float(np.median(np.diff(stamps))) if len(stamps) > 1 else 30.0
    half = max(round(0.5 * fps), 1)
    e_own: list[float] = []
    e_at_root: list[float] = []
    e_best: list[float] = []
    yaw: list[float] = []
    tilt: list[float] = []
    up_c: list[float] = []
    up_1: list[float] = []
    walk_c: list[float] = []
    walk_1: list[float] = []
    swapped = n_pairs = 0
    for f, o, h, p in _observed_pairs(frames, obs):
        T, K = np.asarray(f.T_world_cam, np.float64), o.intrinsics
        swapped_kp = np.asarray(p.keypoints_2d, np.float64)[
            side_swap(keypoint_names(KeypointFormat(p.keypoint_format)))]
        Jc = (np.asarray(h.joints, np.float64) - T[:3, 3]) @ T[:3, :3]
        rc = (np.asarray(h.root_position, np.float64) - T[:3, 3]) @ T[:3, :3]
        cam = np.eye(4)  # stage I's camera-frame bodies: the camera frame as the world
        own = person_errors(np.asarray(p.joints_3d, np.float64), p, cam, K)
        if not len(own):
            continue
        n_pairs += 1
        e_own += list(own)
        e_at_root += list(person_errors(Jc - rc + np.asarray(p.root_position, np.float64), p,
                                        cam, K))  # fmt: skip
        lab = person_errors(h.joints, p, T, K)
        swp = person_errors(h.joints, replace(p, keypoints_2d=swapped_kp), T, K)
        better = len(swp) > 0 and float(np.median(swp)) < float(np.median(lab))
        swapped += int(better)
        e_best += list(swp if better else lab)
        Rw = np.asarray(axis_angle_to_matrix(np.asarray(h.root_orient, np.float64)))
        R1 = T[:3, :3] @ np.asarray(axis_angle_to_matrix(np.asarray(p.root_orient, np.float64)))
        tilt.append(_angle(Rw[:, 1], R1[:, 1]))  # SMPL body y is up, z forward
        yaw.append(_angle(Rw[:2, 2], R1[:2, 2]))
        up_c.append(_angle(Rw[:, 1], np.array([0.0, 0.0, 1.0])))
        up_1.append(_angle(R1[:, 1], np.array([0.0, 0.0, 1.0])))
        P, k = roots[h.track_id], f.frame_index
        if k - half in P and k + half in P:
            v = (P[k + half] - P[k - half])[:2]
            if float(np.linalg.norm(v)) * fps / (2 * half) > 0.6:
                walk_c.append(_angle(Rw[:2, 2], v))
                walk_1.append(_angle(R1[:2, 2], v))
    if not n_pairs:
        return
    print("what stage IV changed (person-frames seen by both):")
    print(f"  stage I's own fit px, median / p90: {np.median(e_own):.2f} / {_pct(e_own, 90):.2f}")
    print(f"  committed body at stage I's root px: {np.median(e_at_root):.2f} / "
          f"{_pct(e_at_root, 90):.2f} (the rest is where the root is)")
    print(f"  orientation vs stage I deg, median / p90: turn about up {np.median(yaw):.1f} / "
          f"{_pct(yaw, 90):.1f}, tilt of the up axis {np.median(tilt):.1f} / {_pct(tilt, 90):.1f}")
    print(f"  body up axis vs world up deg, median: committed {np.median(up_c):.1f}, stage I "
          f"(through the committed camera) {np.median(up_1):.1f}")
    if walk_c:
        wc, w1 = np.asarray(walk_c), np.asarray(walk_1)
        print(f"  facing vs walking direction deg ({len(wc)} walking person-frames), median / "
              f"share over 90: committed {np.median(wc):.1f} / {np.mean(wc > 90):.2f}, stage I "
              f"{np.median(w1):.1f} / {np.mean(w1 > 90):.2f}")
    print(f"  against the better of stage I's labels and their left / right swap px: "
          f"{np.median(e_best):.2f} / {_pct(e_best, 90):.2f} (swap better on {swapped} of "
          f"{n_pairs} person-frames)")


if __name__ == "__main__":
    raise SystemExit(main())
