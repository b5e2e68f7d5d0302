"""The offline pipeline is deterministic: the same observations give the same committed output,
bit for bit, in two fresh processes (torch on one thread as in the nodes, or on the process
default), through the node defaults (CVAE stage II, learned stage III, stage IV with camera
evidence) at message precision, as the graph runs them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r"""
import hashlib, sys
import numpy as np
import torch
if sys.argv[1] != "default":
    torch.set_num_threads(int(sys.argv[1]))
from glamr_core.stages import StreamingChain
from glamr_core.synth.bodyfns import joints_fn
from glamr_core.synth.camera import CameraPathConfig
from glamr_core.synth.scene import SequenceSpec, generate_sequence
from glamr_core.types import CameraDelta
from tests.core.synth.helpers import pool

spec = SequenceSpec(name="t", seed=5, duration_s=2.0, num_people=2,
                    camera=CameraPathConfig("pan", pan_amplitude_deg=10.0))
seq = generate_sequence(spec, pool(), joints_fn(), "test")
obs = seq.observations
gt = seq.ground_truth_frames()
for a, b in zip(obs[:-1], obs[1:]):  # measured rotations with a still centre, as stage I gives
    Ra, Rb = gt[a.frame_index].T_world_cam[:3, :3], gt[b.frame_index].T_world_cam[:3, :3]
    b.camera_delta = CameraDelta(Ra.T @ Rb, a.stamp_ns, 100, 0.3, "still", 0.0)
out = StreamingChain(message_precision=True).run(obs)
h = hashlib.sha256()
for f in out:
    h.update(np.ascontiguousarray(f.T_world_cam, np.float64).tobytes())
    for p in f.humans:
        h.update(p.track_id.encode())
        h.update(np.ascontiguousarray(p.joints, np.float64).tobytes())
print(len(out), h.hexdigest())
"""


def _run(threads: str) -> str:
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
           "PYTHONHASHSEED": "random"}  # fmt: skip
    r = subprocess.run([sys.executable, "-c", SCRIPT, threads], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=600)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout.strip().splitlines()[-1]


def test_two_fresh_processes_give_bit_identical_committed_outputs() -> None:
    a, b = _run("1"), _run("default")
    n = int(a.split()[0])
    assert n == 60, a  # 2 s at 30 fps: one committed output per frame
    assert a == b
