"""How well a hidden walker's heading is extrapolated from its last seen stretch, on the corpus.

For random moments of walking clips (pelvis faster than 0.3 m/s over the last 0.5 s), the heading
after a gap of G frames is predicted from the SPAN seconds before (2 deg of noise per frame, as
stage I's orientations): held, a constant turn rate (line fit), or that rate decaying with time
constant TAU. Prints the mean (median) absolute error, deg, per gap length (docs/optimizer.md,
session 22: why the causal smoother holds the heading of a hidden person).

    python scripts/heading_extrapolation_corpus.py [--split train] [--scheme kinds]
"""

from __future__ import annotations

import argparse

import numpy as np

from glamr_core import geometry as geo
from glamr_core.corpus.dataset import load_split

GAPS = (15, 30, 60, 120, 171)
SPANS = (0.5, 1.0)
TAUS: tuple[float | None, ...] = (None, 0.5, 1.0, 2.0, 4.0)  # None: a constant rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="train")
    ap.add_argument("--scheme", default="kinds")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    ds = load_split(a.split, scheme=a.scheme)
    fps = ds.fps
    res: dict[tuple[float, int, str], list[float]] = {}

    def wrap_deg(x: float) -> float:
        return abs(float(np.degrees(geo.wrap_angle(np.asarray(x)))))

    for clip in ds:
        T = clip.num_frames
        if T - max(GAPS) < 60:
            continue
        R = geo.axis_angle_to_matrix(clip.root_orient.astype(np.float64))
        h = np.unwrap(np.asarray(geo.heading(R)))
        xy = clip.root_position[:, :2].astype(np.float64)
        for _ in range(max(1, T // 100)):
            t = int(rng.integers(int(fps), T - max(GAPS)))
            if np.linalg.norm(xy[t] - xy[t - int(fps * 0.5)]) / 0.5 < 0.3:
                continue
            for span in SPANS:
                n = int(span * fps)
                hh = h[t - n : t + 1] + rng.normal(0, np.radians(2.0), n + 1)
                rate = float(np.polyfit(np.arange(-n, 1) / fps, hh, 1)[0])
                for g in GAPS:
                    dt, truth = g / fps, float(h[t + g] - h[t])
                    res.setdefault((span, g, "held"), []).append(wrap_deg(truth))
                    for tau in TAUS:
                        pred = rate * dt if tau is None else rate * tau * (1 - np.exp(-dt / tau))
                        res.setdefault((span, g, f"tau {tau}"), []).append(wrap_deg(truth - pred))
    n = len(res.get((SPANS[0], GAPS[0], "held"), []))
    print(f"corpus split {a.split} ({a.scheme}), {len(ds)} clips, {n} walking moments")
    for span in SPANS:
        print(f"\nfit over {span} s | " + " | ".join(f"gap {g}" for g in GAPS))
        for m in ["held"] + [f"tau {t}" for t in TAUS]:
            label = "constant rate" if m == "tau None" else m
            cells = [f"{np.mean(res[(span, g, m)]):5.1f} ({np.median(res[(span, g, m)]):4.1f})"
                     for g in GAPS]  # fmt: skip
            print(f"{label:13s} | " + " | ".join(cells))


if __name__ == "__main__":
    main()
