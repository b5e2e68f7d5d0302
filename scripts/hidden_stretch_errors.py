"""Root errors by time since the person was last seen: batch vs causal, exact camera.

With the camera given exactly (a robot's TF without drift), what is left of G-MPJPE is where
the people are put. This splits the root's horizontal and heading errors by the number of
frames since the person was last visible (0 = seen in this frame), so the cost of the causal
smoother's extrapolation through long occlusions shows beside the batch method's
interpolation (docs/optimizer.md, "Session 17").

    python scripts/hidden_stretch_errors.py [--suite glamr-synth-v2] [--frames 600] [--out F]
        [--param NODE.PATH:=VALUE ...]

Also prints each sequence's G-MPJPE (batch / causal) on the same runs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core import evaluation as E
from glamr_core import geometry as geo
from glamr_core.bench import pipeline as BP
from glamr_core.config import GlamrConfig, apply_overrides
from glamr_core.odometry import OdometryDrift
from glamr_core.stages import StreamingChain, run_batch

BINS = [(0, 0), (1, 10), (11, 30), (31, 60), (61, 120), (121, 10**9)]


def _since_seen(observed: np.ndarray) -> np.ndarray:
    out = np.full(len(observed), 10**9, dtype=np.int64)
    last = None
    for i, v in enumerate(observed):
        if v:
            last = i
        if last is not None:
            out[i] = i - last
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="glamr-synth-v2")
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--only", nargs="+", default=["pan_1p", "pan_2p", "walk_1p", "walk_2p",
                                                  "orbit_1p"])  # fmt: skip
    ap.add_argument("--param", action="append", default=[])
    ap.add_argument("--out", type=Path, default=None, help="also write the rows as JSON here")
    a = ap.parse_args()
    cfg = apply_overrides(GlamrConfig(), a.param) if a.param else GlamrConfig()
    seqs = BP._sequences(argparse.Namespace(suite=a.suite, suite_dir=None), a.only, a.frames)
    rows: dict[str, dict[str, list[float]]] = {}
    gm: dict[str, dict[str, float]] = {}
    for name, s in seqs:
        ev = BP.tf_evidence(s, OdometryDrift(0.0, 0.0))
        runs = {"batch": run_batch(s.observations, cfg, camera_evidence=ev).frames,
                "causal": StreamingChain(cfg, camera_evidence=ev).run(s.observations)}  # fmt: skip
        for label, frames in runs.items():
            sc = E.score_sequence(name, [frames], s.ground_truth, 30.0, None)
            gm.setdefault(name, {})[label] = round(float(sc.total.to_dict()["g_mpjpe"] or 0.0), 1)
        gi = E._index_frames(s.ground_truth, committed_only=False)
        gt_frames = [gi[k] for k in sorted(gi)]
        pids = sorted({h.track_id for f in s.ground_truth for h in f.humans})
        truth = {pid: E._person_arrays(gt_frames, pid) for pid in pids}
        for label, frames in runs.items():
            r = E._index_frames(frames, committed_only=True)
            for pid in pids:
                st, g_all = truth[pid]
                since = _since_seen(g_all.observed)
                keep = np.array([i for i, k in enumerate(st) if k in r and any(
                    h.track_id == pid for h in r[k].humans)], dtype=np.int64)  # fmt: skip
                _, p = E._person_arrays([r[st[i]] for i in keep], pid)
                g = E._take(g_all, keep)
                dxy = np.linalg.norm(p.root_position[:, :2] - g.root_position[:, :2], axis=1)
                hp = np.asarray(geo.heading(geo.axis_angle_to_matrix(p.root_orient)))
                hg = np.asarray(geo.heading(geo.axis_angle_to_matrix(g.root_orient)))
                dh = np.degrees(np.abs(np.asarray(geo.wrap_angle(hp - hg))))
                for lo, hi in BINS:
                    m = (since[keep] >= lo) & (since[keep] <= hi)
                    key = f"{label}|{lo}-{hi if hi < 10**9 else ''}"
                    rows.setdefault(key, {"xy": [], "h": []})
                    rows[key]["xy"] += dxy[m].tolist()
                    rows[key]["h"] += dh[m].tolist()
    print(f"suite {a.suite}, {', '.join(a.only)}, {a.frames} frames, exact camera TF, "
          f"node defaults{' + ' + ' '.join(a.param) if a.param else ''}\n")
    print("| frames since last seen | person-frames | batch root xy m median / p90 | causal "
          "root xy m median / p90 | batch heading deg median | causal heading deg median |")
    print("|---|---|---|---|---|---|")
    table = []
    for lo, hi in BINS:
        tag = f"{lo}-{hi if hi < 10**9 else ''}"
        b, c = rows.get(f"batch|{tag}"), rows.get(f"causal|{tag}")
        if not b or not b["xy"] or not c:
            continue
        rec: dict[str, Any] = {"since": tag, "n": len(b["xy"]),
               "batch_xy": [float(np.median(b["xy"])), float(np.percentile(b["xy"], 90))],
               "causal_xy": [float(np.median(c["xy"])), float(np.percentile(c["xy"], 90))],
               "batch_heading": float(np.median(b["h"])),
               "causal_heading": float(np.median(c["h"]))}  # fmt: skip
        table.append(rec)
        print(f"| {tag} | {rec['n']} | {rec['batch_xy'][0]:.2f} / {rec['batch_xy'][1]:.2f} | "
              f"{rec['causal_xy'][0]:.2f} / {rec['causal_xy'][1]:.2f} | "
              f"{rec['batch_heading']:.1f} | {rec['causal_heading']:.1f} |")
    print("\n| sequence | batch G-MPJPE mm | causal G-MPJPE mm |\n|---|---|---|")
    for name, by in gm.items():
        print(f"| {name} | {by['batch']:.1f} | {by['causal']:.1f} |")
    if a.out:
        a.out.write_text(json.dumps({"suite": a.suite, "sequences": a.only, "frames": a.frames,
                                     "param": a.param, "rows": table, "g_mpjpe": gm},
                                    indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
