"""The demo bag's world figures under invisible perturbations: is a change's effect on the demo
a real one, or a new draw of a chaotic run? (docs/stage1.md, round 12.)

The demo bag is remade with JPEG qualities around its own (80: the committed bag, byte for
byte), which changes every pixel by a grey level or so and nothing a person could see. Each
bag goes through ``glamr run`` (the node graph, default parameters) once per variant: "default"
and every ``--variant NAME=NODE.PARAM:=VALUE[,NODE.PARAM:=VALUE]``. The table has one row per
bag and variant (reprojection vs stage I median / p90 px, person-frames, ids, camera centre,
farthest person, feet p95, rotation error) and, per variant, the median and mean over the bags
and the number of bags over the issue's 5 px.

    python scripts/demo_family.py --variant float=tracker_hmr.pose_detector_model:=float \\
        --out docs/results/demo_family_detector

``--make-bag "ARGS"``: the family of another bag instead, each made by ``glamr make-bag VIDEO
--out BAG ARGS --format jpeg --jpeg-quality Q`` (VIDEO: the shared vtest.avi), e.g. session
20's fast pan: ``--make-bag "--fps 10 --scale 0.5 --max-frames 200 --pan-amp 20 --pan-period 3
--focal 600" --qualities 76 78 80 82 84 --work build/family_fastpan``.

Each run takes about 30 s here (11 bags x 2 variants: about 12 min); bags and runs go to
``--work`` (default build/demo_family) and are reused when they are already there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bags"))

from make_demo_bag import demo_config

from glamr_core.paths import data_file, repo_root
from glamr_ros.tools.make_bag import make_bag

QUALITIES = (75, 76, 77, 78, 79, 80, 81, 82, 83, 84, 85)


def _row(summary: dict[str, Any]) -> dict[str, Any]:
    w = summary["world"]
    return {
        "reprojection_median_px": w["reprojection_px"]["median"],
        "reprojection_p90_px": w["reprojection_px"]["p90"],
        "person_frames": w["off_evidence"]["of"],
        "ids": len(summary["people"]),
        "camera_centre_max_m": w["camera_centre"]["max_from_start_m"],
        "farthest_person_m": w["person_distance_m"]["max"],
        "feet_p95_m": w["ground"]["lowest_foot_distance_m"]["p95"],
        "rotation_error_median_deg": summary["camera_rotation_error_deg"]["median"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="NAME=P:=V[,P:=V]",
        help="a variant beside the defaults: glamr run --param for each P:=V",
    )
    ap.add_argument("--qualities", type=int, nargs="+", default=list(QUALITIES))
    ap.add_argument(
        "--make-bag",
        default=None,
        metavar="ARGS",
        help="glamr make-bag options of another bag (default: the demo bag's)",
    )
    ap.add_argument("--work", type=Path, default=repo_root() / "build" / "demo_family")
    ap.add_argument("--out", type=Path, default=None, help="write OUT.md and OUT.json")
    a = ap.parse_args()
    variants: dict[str, list[str]] = {"default": []}
    for v in a.variant:
        name, _, params = v.partition("=")
        if not name or not params:
            ap.error(f"--variant {v!r}: expected NAME=NODE.PARAM:=VALUE[,...]")
        variants[name] = params.split(",")
    a.work.mkdir(parents=True, exist_ok=True)
    rows = []
    for q in a.qualities:
        demo = a.make_bag is None
        bag = repo_root() / "bags" / "demo" if demo and q == 80 else a.work / f"bag_q{q}"
        if not (bag / "metadata.yaml").exists() and demo:
            make_bag(dataclasses.replace(demo_config(bag), jpeg_quality=q))
        elif not (bag / "metadata.yaml").exists():
            cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "make-bag",
                   str(data_file("videos/vtest.avi")), "--out", str(bag), *shlex.split(a.make_bag),
                   "--format", "jpeg", "--jpeg-quality", str(q), "--quiet"]  # fmt: skip
            subprocess.run(cmd, check=True, capture_output=True)
        for name, params in variants.items():
            out = a.work / f"run_q{q}_{name}"
            if not (out / "summary.json").exists():
                cmd = [sys.executable, "-m", "glamr_ros.tools.cli", "run", str(bag), "--out",
                       str(out), "--quiet", "--no-video"]  # fmt: skip
                for p in params:
                    cmd += ["--param", p]
                res = subprocess.run(cmd, capture_output=True, text=True, check=False)
                if not (out / "summary.json").exists():
                    print(res.stdout[-2000:], res.stderr[-2000:], file=sys.stderr)
                    raise SystemExit(f"glamr run failed on {bag} ({name})")
            s = json.loads((out / "summary.json").read_text())
            rows.append({"jpeg_quality": q, "variant": name, **_row(s)})
            print(f"q{q} {name}: {rows[-1]['reprojection_median_px']:.2f} px", flush=True)
    lines = [
        "| JPEG quality | variant | reprojection median / p90 px | person-frames | ids | "
        "camera centre m | farthest person m | feet p95 m | rotation error deg |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        demo = " (the demo bag)" if r["jpeg_quality"] == 80 and a.make_bag is None else ""
        lines.append(
            f"| {r['jpeg_quality']}{demo} | {r['variant']} | {r['reprojection_median_px']:.2f} / "
            f"{r['reprojection_p90_px']:.2f} | {r['person_frames']} | {r['ids']} | "
            f"{r['camera_centre_max_m']:.3f} | {r['farthest_person_m']:.1f} | "
            f"{r['feet_p95_m']:.3f} | {r['rotation_error_median_deg']:.3f} |"
        )
    lines += ["", "| variant | reprojection median px: median / mean / min-max over the bags | "
              "p90 px, median | bags over 5 px | person-frames, sum | ids, median |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    agg = {}
    for name, params in variants.items():
        rs = [r for r in rows if r["variant"] == name]
        med = [r["reprojection_median_px"] for r in rs]
        agg[name] = {
            "params": params,
            "bags": len(rs),
            "reprojection_median_of_medians_px": statistics.median(med),
            "reprojection_mean_of_medians_px": statistics.fmean(med),
            "reprojection_min_px": min(med),
            "reprojection_max_px": max(med),
            "p90_median_px": statistics.median(r["reprojection_p90_px"] for r in rs),
            "bags_over_5px": sum(m > 5.0 for m in med),
            "person_frames": sum(r["person_frames"] for r in rs),
            "ids_median": statistics.median(r["ids"] for r in rs),
        }
        g = agg[name]
        lines.append(
            f"| {name} {' '.join(params)} | {g['reprojection_median_of_medians_px']:.2f} / "
            f"{g['reprojection_mean_of_medians_px']:.2f} / {g['reprojection_min_px']:.2f}-"
            f"{g['reprojection_max_px']:.2f} | {g['p90_median_px']:.2f} | {g['bags_over_5px']} "
            f"of {g['bags']} | {g['person_frames']} | {g['ids_median']:g} |"
        )
    text = "\n".join(lines)
    print(text)
    if a.out is not None:
        cmd = "python scripts/demo_family.py " + " ".join(
            [f"--variant {v}" for v in a.variant]
            + ([f"--qualities {' '.join(map(str, a.qualities))}"]
               if tuple(a.qualities) != QUALITIES else [])
            + ([f"--make-bag {shlex.quote(a.make_bag)}"] if a.make_bag else [])
            + ([f"--work {a.work}"] if a.work != repo_root() / "build" / "demo_family" else [])
            + [f"--out {a.out}"]
        )  # fmt: skip
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.with_suffix(".json").write_text(
            json.dumps({"command": cmd, "rows": rows, "variants": agg}, indent=1)
        )
        a.out.with_suffix(".md").write_text(
            f"# {'The demo bag' if a.make_bag is None else 'A bag'}'s world figures under "
            "invisible perturbations\n\n"
            f"Command: `{cmd}`\n\nEach bag: "
            + (
                "bags/make_demo_bag.py's settings with that JPEG quality (80 is the committed "
                "demo bag)"
                if a.make_bag is None
                else f"`glamr make-bag vtest.avi {a.make_bag}` at that JPEG quality"
            )
            + f"; each run `glamr run BAG` with the variant's `--param`s.\n\n{text}\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
