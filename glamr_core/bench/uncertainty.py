"""``glamr bench-uncertainty``: is the root-position covariance on /humans/global_poses
calibrated, and how good is the published velocity?

Runs the node defaults (``glamr_core.config.GlamrConfig`` with the ``--param`` overrides)
through the product's code, :class:`glamr_core.stages.StreamingChain` (causal, what the node
graph does) and :func:`glamr_core.stages.run_batch` (the batch reference), on sequences of the
synthetic suite, and compares every committed person-frame with the truth:

- root-position error on the ground plane (x, y) against the 2 x 2 block of the published
  ``position_covariance`` (glamr_core.optimizer.uncertainty): the share of errors inside the
  1-sigma and 2-sigma ellipses (Mahalanobis d^2 <= 1 / <= 4; ideal 39.3 % / 86.5 %);
- one scale of the covariance (``optimizer.covariance_scale`` relative to the configured one) is
  fitted (median d^2 = 2 ln 2) on the ``--fit`` sequences, batch and causal pooled, and the
  shares are reported with it on the other (held-out) sequences, per sequence and pooled, and
  with the configured scale as published;
- velocity error: the norm of the horizontal velocity error (m/s) against the truth's
  true velocity (a +-1 frame difference of the true positions; median, p90).

With ``--tf`` (default) the camera comes from a robot's TF of the true camera with odometry
drift (``--tf-scale-error`` / ``--tf-yaw-drift``, as ``glamr bench-pipeline --tf``) and the
outputs are in odom, the true world at frame 0: no alignment. With ``--no-tf`` the outputs are
in stage IV's own world, whose gauge is the first person's start (position and heading); each
sequence's estimate is aligned to the truth by that pose (xy and yaw), covariances rotated with
it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from glamr_core import config as cfgmod
from glamr_core.bench.pipeline import _sequences, tf_evidence
from glamr_core.bench.report import write_report
from glamr_core.config import GlamrConfig
from glamr_core.odometry import OdometryDrift
from glamr_core.optimizer.uncertainty import (
    ONE_SIGMA_2D,
    TWO_SIGMA_2D,
    central_velocity,
    ellipse_shares,
    fit_scale,
    mahalanobis2,
)
from glamr_core.paths import repo_root
from glamr_core.stages import StreamingChain, run_batch
from glamr_core.synth.bags import SequenceBag
from glamr_core.synth.suite import SUITE_VERSIONS
from glamr_core.types import FrameWorldPoses, split_origin

FloatArray = npt.NDArray[np.float64]
Method = Callable[[SequenceBag], list[FrameWorldPoses]]

FIT_SEQUENCES = ("pan_1p", "orbit_1p", "walk_2p")
HELD_OUT_SEQUENCES = ("walk_1p", "pan_2p", "orbit_2p", "pan_occluded_2p", "walk_back_3p",
                      "static_1p")  # fmt: skip


def _yaw(R: FloatArray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def person_frames(frames: list[FrameWorldPoses], gt: list[FrameWorldPoses], align: bool
                  ) -> dict[str, FloatArray]:  # fmt: skip
    """Every committed person-frame with a covariance, matched to the truth by track id (a
    re-entry suffix ``#n`` dropped): 2D errors (n, 2), 2 x 2 covariances (n, 2, 2), estimated
    and true horizontal velocities (n, 2), seconds since the person was last seen (n,; 0 when
    observed). ``align``: first rotate / shift the estimate so that
    the first person's first frame matches the truth in xy and yaw (stage IV's own world)."""
    from glamr_core.geometry import axis_angle_to_matrix

    truth: dict[str, dict[int, tuple[int, FloatArray, FloatArray]]] = {}
    for f in gt:
        for h in f.humans:
            truth.setdefault(h.track_id, {})[f.stamp_ns] = (f.stamp_ns, h.root_position,
                                                            h.root_orient)  # fmt: skip
    true_v: dict[tuple[str, int], FloatArray] = {}
    for tid, by in truth.items():
        st = sorted(by)
        p = np.stack([by[s][1] for s in st])
        for k, s in enumerate(st):
            true_v[(tid, s)] = central_velocity(p, st, k, 1)[:2]  # about instantaneous
    Rz, shift = np.eye(2), np.zeros(2)
    if align:
        first = next(((f, h) for f in frames for h in f.humans
                      if split_origin(h.track_id) in truth
                      and f.stamp_ns in truth[split_origin(h.track_id)]), None)  # fmt: skip
        if first is not None:
            f, h = first
            _, tp, to = truth[split_origin(h.track_id)][f.stamp_ns]
            a = _yaw(np.asarray(axis_angle_to_matrix(to))) - _yaw(
                np.asarray(axis_angle_to_matrix(h.root_orient)))
            c, s = np.cos(a), np.sin(a)
            Rz = np.array([[c, -s], [s, c]])
            shift = tp[:2] - Rz @ h.root_position[:2]
    err, cov, ve, vt, seen = [], [], [], [], []
    for f in frames:
        for h in f.humans:
            tid = split_origin(h.track_id)
            t = truth.get(tid, {}).get(f.stamp_ns)
            if t is None or h.position_covariance is None:
                continue
            seen.append(0.0 if h.observed or h.time_since_seen is None else h.time_since_seen)
            err.append(Rz @ h.root_position[:2] + shift - t[1][:2])
            cov.append(Rz @ h.position_covariance[:2, :2] @ Rz.T)
            v = h.velocity if h.velocity is not None else np.zeros(3)
            ve.append(Rz @ v[:2])
            vt.append(true_v[(tid, f.stamp_ns)])
    z = np.zeros((0, 2))
    return {"err": np.array(err) if err else z, "cov": np.array(cov) if cov else z[:, :, None],
            "v_est": np.array(ve) if ve else z, "v_true": np.array(vt) if vt else z,
            "seen": np.array(seen, np.float64)}  # fmt: skip


def _model(raw: FloatArray, scale: float, floor: float, growth: float = 0.0,
           seen: FloatArray | None = None) -> FloatArray:  # fmt: skip
    """The published covariance model (glamr_core.stages.OptimizerStage.human, on the ground
    plane): scale x the normal equations' + floor^2 I + (growth x seconds since seen)^2 I."""
    var = np.full(raw.shape[0], floor**2)
    if growth and seen is not None:
        var = var + (growth * seen) ** 2
    out: FloatArray = raw * scale + var[:, None, None] * np.eye(raw.shape[-1])
    return out


def _loss(err: FloatArray, cov: FloatArray) -> float:
    one, two = ellipse_shares(err, cov)
    return float((one - ONE_SIGMA_2D) ** 2 + (two - TWO_SIGMA_2D) ** 2)


def _grid_fit(err: FloatArray, raw: FloatArray, seen: FloatArray | None,
              growths: FloatArray, floors: FloatArray, scales: FloatArray
              ) -> tuple[float, float, float]:  # fmt: skip
    """(scale, floor, growth) on the grid whose :func:`_model` brings the 1-sigma / 2-sigma
    shares on ``err`` closest to the ideal (the first best in growth, floor, scale order)."""
    best = (float("inf"), 1.0, 0.0, 0.0)
    for g in growths:
        for f in floors:
            for c in scales:
                loss = _loss(err, _model(raw, float(c), float(f), float(g), seen))
                if loss < best[0]:
                    best = (loss, float(c), float(f), float(g))
    return best[1], best[2], best[3]


def fit_scale_floor(err: FloatArray, raw: FloatArray) -> tuple[float, float]:
    """(scale, floor m) of :func:`_model` whose 1-sigma / 2-sigma shares on ``err`` come
    closest to the ideal (least squares over a grid: scale 10^-2 .. 10^2, floor 0 .. 0.6 m)."""
    c, f, _ = _grid_fit(err, raw, None, np.zeros(1), np.arange(0.0, 0.6001, 0.01),
                        np.logspace(-2, 2, 81))  # fmt: skip
    return c, f


def fit_scale_floor_growth(err: FloatArray, raw: FloatArray, seen: FloatArray
                           ) -> tuple[float, float, float]:  # fmt: skip
    """(scale, floor m, growth m/s) of :func:`_model` whose 1-sigma / 2-sigma shares on
    ``err`` come closest to the ideal (grid: scale 10^-2 .. 10^2, floor 0 .. 0.4 m, growth
    0 .. 1 m/s)."""
    return _grid_fit(err, raw, seen, np.arange(0.0, 1.0001, 0.05), np.arange(0.0, 0.4001, 0.02),
                     np.logspace(-2, 2, 41))  # fmt: skip


HIDDEN_SPLIT_S = 2.0
"""Person-frames hidden for longer than this are reported apart (the extrapolated ones)."""


def _stats(pf: dict[str, FloatArray], scale: float, floor: float = 0.0, growth: float = 0.0
           ) -> dict[str, Any]:  # fmt: skip
    n = int(pf["err"].shape[0])
    if n == 0:
        return {"n": 0}
    cov = _model(pf["raw"], scale, floor, growth, pf["seen"])
    one, two = ellipse_shares(pf["err"], cov)
    d2 = mahalanobis2(pf["err"], cov)
    verr = np.linalg.norm(pf["v_est"] - pf["v_true"], axis=1)
    sig = np.sqrt(np.linalg.eigvalsh(cov))
    return {
        "n": n, "within_1sigma": one, "within_2sigma": two,
        "median_d2": float(np.median(d2)),
        "error_m_median": float(np.median(np.linalg.norm(pf["err"], axis=1))),
        "sigma_major_m_median": float(np.median(sig[:, -1])),
        "velocity_error_mps_median": float(np.median(verr)),
        "velocity_error_mps_p90": float(np.percentile(verr, 90)),
        "true_speed_mps_median": float(np.median(np.linalg.norm(pf["v_true"], axis=1))),
    }  # fmt: skip


def _pool(items: list[dict[str, FloatArray]]) -> dict[str, FloatArray]:
    return {k: np.concatenate([i[k] for i in items]) for k in items[0]} if items else {}


def methods(cfg: GlamrConfig, drift: OdometryDrift | None) -> list[tuple[str, Method]]:
    def ev(s: SequenceBag) -> dict[int, tuple[Any, ...]] | None:
        return None if drift is None else tf_evidence(s, drift)

    c = cfg.optimizer.causal
    return [
        ("batch", lambda s: run_batch(s.observations, cfg, camera_evidence=ev(s)).frames),
        (f"causal L={c.lag} W={c.window} S={c.stride}",
         lambda s: StreamingChain(cfg, camera_evidence=ev(s)).run(s.observations)),
    ]  # fmt: skip


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(1)
    cfg = cfgmod.apply_overrides(GlamrConfig(), list(args.param))
    conf_text = cfgmod.describe_text(cfg)
    print(f"configuration: {conf_text}", file=sys.stderr)
    drift = OdometryDrift(args.tf_scale_error, args.tf_yaw_drift) if args.tf else None
    fit_names, held = list(args.fit), list(args.held_out)
    seqs = _sequences(args, fit_names + held, args.frames)
    per: dict[str, dict[str, dict[str, FloatArray]]] = {}
    for label, fn in methods(cfg, drift):
        per[label] = {}
        for name, seq in seqs:
            t0 = time.perf_counter()
            pf = person_frames(fn(seq), seq.ground_truth, align=drift is None)
            oc = cfg.optimizer  # back to the normal equations' covariance (glamr_core.stages)
            pub = _model(np.zeros_like(pf["cov"]), 1.0, oc.covariance_floor_m,
                         oc.covariance_hidden_growth_mps, pf["seen"])  # fmt: skip
            pf["raw"] = (pf["cov"] - pub) / oc.covariance_scale
            per[label][name] = pf
            print(f"  {label} {name}: {pf['err'].shape[0]} person-frames, "
                  f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)  # fmt: skip
    fit_pool = _pool([per[m][n] for m in per for n in fit_names if n in per[m]])
    scale = fit_scale(fit_pool["err"], fit_pool["raw"]) if fit_pool else 1.0
    s2, f2 = fit_scale_floor(fit_pool["err"], fit_pool["raw"]) if fit_pool else (1.0, 0.0)
    s3, f3, g3 = (fit_scale_floor_growth(fit_pool["err"], fit_pool["raw"], fit_pool["seen"])
                  if fit_pool else (1.0, 0.0, 0.0))  # fmt: skip
    oc = cfg.optimizer
    models = {"published": (oc.covariance_scale, oc.covariance_floor_m,
                            oc.covariance_hidden_growth_mps),
              "one scale": (scale, 0.0, 0.0), "scale + floor": (s2, f2, 0.0),
              "scale + floor + growth": (s3, f3, g3)}  # fmt: skip
    rows: list[dict[str, Any]] = []
    for label in per:
        for name in fit_names + held:
            if name not in per[label]:
                continue
            rows.append({"method": label, "sequence": name,
                         "role": "fit" if name in fit_names else "held out",
                         **{k: _stats(per[label][name], *m) for k, m in models.items()}})
        for role, names in (("held out", held), ("fit", fit_names)):
            pool = _pool([per[label][n] for n in names if n in per[label]])
            if pool:
                rows.append({"method": label, "sequence": f"all {role}", "role": role,
                             **{k: _stats(pool, *m) for k, m in models.items()}})
            if pool and role == "held out":  # seen, briefly hidden, extrapolated
                for part, keep in (
                    ("seen", pool["seen"] <= 0.0),
                    (f"hidden <= {HIDDEN_SPLIT_S:g} s",
                     (pool["seen"] > 0.0) & (pool["seen"] <= HIDDEN_SPLIT_S)),
                    (f"hidden > {HIDDEN_SPLIT_S:g} s", pool["seen"] > HIDDEN_SPLIT_S),
                ):
                    sub_pool = {k: v[keep] for k, v in pool.items()}
                    rows.append({"method": label, "sequence": f"all held out, {part}",
                                 "role": role,
                                 **{k: _stats(sub_pool, *m) for k, m in models.items()}})
    frame = ("odom (TF with " f"{drift.scale_error:.0%} scale error, "
             f"{drift.yaw_drift_deg_per_min:g} deg/min yaw drift; no alignment)"
             if drift is not None else "stage IV's world, aligned at the first person's start")
    head = ("| method | sequence | role | person-frames | as published: 1 / 2 sigma | one "
            "scale: 1 / 2 sigma | scale + floor: 1 / 2 sigma | scale + floor + growth: 1 / 2 "
            "sigma | error m (median) | major sigma m (median, as published) | velocity error "
            "m/s (median / p90) | true speed m/s |")
    lines = [head, "|" + "---|" * 12]

    def pair(x: dict[str, Any]) -> str:
        return f"{x['within_1sigma']:.1%} / {x['within_2sigma']:.1%}"

    for r in rows:
        a, b, c = r["published"], r["one scale"], r["scale + floor"]
        d = r["scale + floor + growth"]
        if a.get("n", 0) == 0:
            continue
        name = f"**{r['sequence']}**" if r["sequence"].startswith("all") else r["sequence"]
        lines.append(
            f"| {r['method']} | {name} | {r['role']} | {a['n']} | {pair(a)} | {pair(b)} | "
            f"{pair(c)} | {pair(d)} | {a['error_m_median']:.3f} | "
            f"{a['sigma_major_m_median']:.3f} | "
            f"{a['velocity_error_mps_median']:.3f} / {a['velocity_error_mps_p90']:.3f} | "
            f"{a['true_speed_mps_median']:.2f} |")  # fmt: skip
    t = "\n".join(lines)
    fits = (f"published: optimizer.covariance_scale {oc.covariance_scale:g}, "
            f"covariance_floor_m {oc.covariance_floor_m:g}, covariance_hidden_growth_mps "
            f"{oc.covariance_hidden_growth_mps:g} (as run); one scale fitted: {scale:.4g}; "
            f"scale + floor fitted: {s2:.4g}, {f2:.2f} m; scale + floor + growth fitted: "
            f"{s3:.4g}, {f3:.2f} m, {g3:.2f} m/s")
    print(fits)
    print(t)
    md = [
        f"Configuration: {conf_text} (glamr_core.config.GlamrConfig; the same code as the nodes: "
        "glamr_core.stages.StreamingChain / run_batch).", "",
        f"Suite `{args.suite}`, first {args.frames or 'all'} frames of each sequence; frame: "
        f"{frame}. Root-position errors on the ground plane (x, y) against the 2 x 2 block of "
        "each committed person-frame's position_covariance (ideal: 39.3 % within 1 sigma, "
        "86.5 % within 2 sigma). Covariance models, each fitted on the fit sequences only "
        "(batch and causal pooled) and applied to the normal equations' covariance C "
        "(glamr_core.optimizer.uncertainty): 'one scale' c C (median d^2 = 2 ln 2), 'scale + "
        "floor' c C + f^2 I (the 1 / 2 sigma shares closest to the ideal on a grid), 'scale + "
        "floor + growth' c C + (f^2 + (g t)^2) I with t the seconds since the person was last "
        "seen (the same, a 3-parameter grid), 'as "
        f"published' the configuration run. Fits: {fits}. Velocity error: norm of the "
        "horizontal velocity error against the true velocity (+-1 frame difference of the truth). "
        f"Load average at start {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores.", "", t, "",
    ]  # fmt: skip
    report = {"configuration": conf_text, "configuration_full": cfgmod.describe(cfg),
              "suite_version": args.suite, "frames": args.frames, "frame": frame,
              "fit_sequences": fit_names, "held_out_sequences": held,
              "models": models,
              "ideal": {"within_1sigma": ONE_SIGMA_2D, "within_2sigma": TWO_SIGMA_2D},
              "rows": rows}  # fmt: skip
    command = "glamr bench-uncertainty " + " ".join(sys.argv[2:])
    write_report(args.out, "Root-position uncertainty and velocity on /humans/global_poses "
                 "(bench-uncertainty)", "\n".join(md), report, command=command,
                 config={"GlamrConfig": conf_text})  # fmt: skip
    print(f"wrote {args.out}.md / .json", file=sys.stderr)
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                   help="override the node configuration, as `glamr run --param`")
    p.add_argument("--suite", choices=SUITE_VERSIONS, default="glamr-synth-v2")
    p.add_argument("--suite-dir", type=Path, default=None)
    p.add_argument("--frames", type=int, default=600, help="truncate sequences (0 = all)")
    p.add_argument("--fit", nargs="+", default=list(FIT_SEQUENCES), metavar="NAME",
                   help="sequences the one covariance scale is fitted on")
    p.add_argument("--held-out", nargs="+", default=list(HELD_OUT_SEQUENCES), metavar="NAME",
                   help="sequences calibration is reported on")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--tf", dest="tf", action="store_true", default=True,
                   help="camera from a robot's TF with odometry drift (default)")
    g.add_argument("--no-tf", dest="tf", action="store_false",
                   help="no TF: stage IV's own world, aligned at the first person's start")
    p.add_argument("--tf-scale-error", type=float, default=0.01)
    p.add_argument("--tf-yaw-drift", type=float, default=3.0, help="deg per minute")
    p.add_argument("--out", type=Path,
                   default=repo_root() / "docs" / "results" / "uncertainty_calibration")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="glamr bench-uncertainty", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())


__all__ = ["FIT_SEQUENCES", "HELD_OUT_SEQUENCES", "main", "person_frames"]
