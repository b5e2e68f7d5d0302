"""StreamingChain (stages II-IV, node defaults + overrides, message precision) on the stage I
record of a ``glamr run`` outputs bag; prints summary.json's world figures and an output hash
(docs/optimizer.md, session 11).

    python scripts/demo_world_figures.py OUTPUTS_BAG [NODE.PATH:=VALUE ...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
from pathlib import Path

import numpy as np

from glamr_core import figures
from glamr_core.config import GlamrConfig, apply_overrides
from glamr_core.stages import StreamingChain


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("outputs", type=Path, help="a glamr run outputs bag (/glamr/observations)")
    ap.add_argument("overrides", nargs="*", help="NODE.PATH:=VALUE parameter overrides")
    a = ap.parse_args()
    got = figures.stage1_from_bag(a.outputs)
    if got is None:
        raise SystemExit(f"{a.outputs} has no /glamr/observations")
    obs, deltas = got
    for f in obs:
        f.camera_delta = deltas.get(f.stamp_ns)
    cfg = apply_overrides(GlamrConfig(), a.overrides) if a.overrides else GlamrConfig()
    out = StreamingChain(cfg, message_precision=True).run(obs)
    w = figures.world_figures(out, obs, deltas)
    h = hashlib.sha256()
    for f in out:
        h.update(np.asarray(f.T_world_cam, np.float64).tobytes())
        for p in f.humans:
            h.update(p.track_id.encode())
            h.update(np.asarray(p.joints, np.float64).tobytes())
    print(json.dumps({"output_sha256": h.hexdigest()[:16], "overrides": a.overrides, **w}))


if __name__ == "__main__":
    main()
