"""Where a run's final reprojection error (summary.json's ``reprojection_px``) comes from.

The committed bodies projected through the committed camera, against stage I's 2D keypoints of
the same frame and person (the pairs and joints of glamr_core.figures.reprojection_errors),
split per person-frame into the centroid offset, the size ratio (projected / observed spread)
and what is left after removing both; the offset also as a share of the person's 2D height
(x right, y down), and the median error per track.

    python scripts/reprojection_breakdown.py OUT/outputs      # a glamr run's outputs bag
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np

from glamr_core.bench.pipeline import read_observations
from glamr_core.figures import MIN_CONFIDENCE, SHOULDERS_TO_ANKLES, _observed_pairs
from glamr_core.keypoints import keypoint_names, smpl_to_keypoints
from glamr_core.synth.bags import read_result_bag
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
