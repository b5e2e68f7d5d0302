"""``glamr bench-player``: player -> subscriber throughput in lockstep mode vs raw bag reading.

For each stream (640x480 rgb8 sensor_msgs/Image, and the same frames as JPEG
sensor_msgs/CompressedImage) it writes a bag of ``--frames`` synthetic frames (smooth moving
pattern plus noise, so JPEG sizes are realistic), then measures in the same run:

1. raw read: :class:`glamr_core.bagio.BagReader` iterating every message's bytes (best of 3,
   warm page cache) -> frames/s and MB/s;
2. lockstep: ``glamr play --lockstep --rate 0`` in one process to a
   :mod:`glamr_ros.tools.frame_sink` in another (raw subscription, CRC of every frame, ack
   after each),
   all on this host over Fast DDS with the project's profile -> frames/s between the first and
   the last arrival, and whether every frame arrived intact (same CDR bytes; Fast DDS may append
   zero padding to a multiple of 4 bytes to payloads under 64 KB, which the check allows for);

and prints a table with lockstep / raw as a ratio. Writes ``<out>/bench_player.md`` and
``.json`` (with the command line that made them).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from glamr_core import bagio, imageconv
from glamr_core.bench.report import write_report
from glamr_core.errors import GlamrError
from glamr_ros.graph.rosenv import PYTHON, RosEnv, lease_domain

T0_NS = 1_700_000_000_000_000_000
TITLE = "Bag player benchmark (lockstep, player -> subscriber in another process)"
REPO = Path(__file__).resolve().parents[2]


def synthetic_frame(index: int, height: int, width: int) -> np.ndarray:
    """A (height, width, 3) uint8 rgb frame: gradients, a moving square, mild noise."""
    y, x = np.mgrid[0:height, 0:width]
    img = np.empty((height, width, 3), np.uint8)
    img[..., 0] = (x * 255 // max(width - 1, 1) + index * 3) % 256
    img[..., 1] = (y * 255 // max(height - 1, 1)) % 256
    img[..., 2] = ((x + y + index * 5) // 4) % 256
    cx = (index * 7) % max(width - 80, 1)
    img[height // 3 : height // 3 + 80, cx : cx + 80] = (240, 30, 30)
    noise = np.random.default_rng(index).integers(0, 12, size=img.shape, dtype=np.uint8)
    return img + noise  # wraps harmlessly at 255


def write_bench_bag(path: Path, kind: str, n: int, height: int, width: int, fps: float) -> str:
    """Write ``n`` frames as ``kind`` ('rgb8' Image or 'jpeg' CompressedImage); return topic."""
    store = bagio.typestore()
    t = store.types
    topic = "/camera/image_raw" if kind == "rgb8" else "/camera/image_raw/compressed"
    msgtype = "sensor_msgs/msg/Image" if kind == "rgb8" else "sensor_msgs/msg/CompressedImage"
    with bagio.BagWriter(path) as bag:
        bag.add_topic(topic, msgtype)
        for i in range(n):
            stamp = T0_NS + round(i * 1e9 / fps)
            header = t["std_msgs/msg/Header"](
                stamp=t["builtin_interfaces/msg/Time"](
                    sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000
                ),
                frame_id="camera_optical",
            )
            px = synthetic_frame(i, height, width)
            if kind == "rgb8":
                msg = t[msgtype](
                    header=header,
                    height=0,
                    width=0,
                    encoding="",
                    is_bigendian=0,
                    step=0,
                    data=np.zeros(0, np.uint8),
                )
                imageconv.fill_image(msg, px, "rgb8")
            else:
                fmt, data = imageconv.array_to_compressed(px, "rgb8", "jpeg", quality=90)
                msg = t[msgtype](header=header, format=fmt, data=np.frombuffer(data, np.uint8))
            bag.write_msg(topic, stamp, msg)
    return topic


def raw_read(path: Path, repeats: int = 3) -> dict[str, float]:
    """Best-of-``repeats`` bag read: frames/s and MB/s of message payload."""
    best = 0.0
    count, nbytes = 0, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        count, nbytes = 0, 0
        with bagio.BagReader(path) as bag:
            for msg in bag.messages():
                count += 1
                nbytes += len(msg.data)
        dt = time.perf_counter() - t0
        best = max(best, count / dt)
    return {"fps": best, "mb_s": best * nbytes / count / 1e6, "mean_bytes": nbytes / count}


def lockstep_run(
    bag: Path, topic: str, msgtype: str, window: int, env: dict[str, str], work: Path
) -> dict[str, Any]:
    """Play ``bag`` in lockstep to a frame sink in another process; throughput and integrity."""
    report = work / f"sink_{topic.replace('/', '_')}.json"
    sink = subprocess.Popen(
        [PYTHON, "-m", "glamr_ros.tools.frame_sink", "--topic", topic, "--type", msgtype,
         "--report", str(report)],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    t0 = time.perf_counter()
    play = subprocess.run(
        [PYTHON, "-m", "glamr_ros.tools.cli", "play", str(bag), "--lockstep", "--rate", "0",
         "--window", str(window), "--frame-topic", topic],
        env=env, cwd=REPO, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    _out, sink_err = sink.communicate(timeout=120)
    if play.returncode != 0 or sink.returncode != 0:
        raise GlamrError(
            f"benchmark run failed: player rc {play.returncode} ({play.stderr.strip()[-500:]}), "
            f"sink rc {sink.returncode} ({sink_err.strip()[-500:]})"
        )
    rep = json.loads(report.read_text())
    with bagio.BagReader(bag) as reader:
        sent = [bytes(m.data) for m in reader.messages()]
    # Fast DDS may append zero padding to a multiple of 4 bytes (seen for payloads < 64 KB);
    # the CDR content is otherwise identical.
    intact = len(sent) == len(rep["crc32"]) and all(
        got in (zlib.crc32(data), zlib.crc32(data + bytes(-len(data) % 4)))
        for data, got in zip(sent, rep["crc32"], strict=False)
    )
    recv = rep["recv_ns"]
    span = (recv[-1] - recv[0]) / 1e9
    fps = (len(recv) - 1) / span if span > 0 else float("nan")
    return {
        "fps": fps,
        "frames": rep["count"],
        "intact": intact,
        "wall_s_incl_startup": wall,
        "player_stdout": play.stdout.strip().splitlines()[-1] if play.stdout.strip() else "",
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr bench-player``."""
    parser.add_argument("--frames", type=int, default=300, help="frames per bag")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--window", type=int, default=4, help="lockstep frames in flight")
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "results", help="results dir")
    parser.add_argument("--no-write", action="store_true", help="print only")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table, write the results."""
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="bench_player_") as tmp, lease_domain() as lease:
        work = Path(tmp)
        env = RosEnv(lease.domain_id).child_env()
        env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
        for kind, msgtype in (
            ("rgb8", "sensor_msgs/msg/Image"),
            ("jpeg", "sensor_msgs/msg/CompressedImage"),
        ):
            bag = work / kind
            topic = write_bench_bag(bag, kind, args.frames, args.height, args.width, 30.0)
            raw = raw_read(bag)
            lock = lockstep_run(bag, topic, msgtype, args.window, env, work)
            rows.append(
                {
                    "stream": f"{args.width}x{args.height} {kind}",
                    "frames": args.frames,
                    "mean_frame_kb": raw["mean_bytes"] / 1e3,
                    "raw_read_fps": raw["fps"],
                    "raw_read_mb_s": raw["mb_s"],
                    "lockstep_fps": lock["fps"],
                    "lockstep_mb_s": lock["fps"] * raw["mean_bytes"] / 1e6,
                    "ratio": lock["fps"] / raw["fps"],
                    "received": lock["frames"],
                    "intact": lock["intact"],
                    "lockstep_wall_s_incl_startup": lock["wall_s_incl_startup"],
                }
            )
    header = (
        "| stream | frames | frame KB | raw read fps | raw MB/s | lockstep fps | lockstep MB/s "
        "| lockstep/raw | received intact |"
    )
    lines = [header, "|" + "---|" * 9]
    for r in rows:
        lines.append(
            f"| {r['stream']} | {r['frames']} | {r['mean_frame_kb']:.0f} | "
            f"{r['raw_read_fps']:.0f} | {r['raw_read_mb_s']:.0f} | {r['lockstep_fps']:.1f} | "
            f"{r['lockstep_mb_s']:.1f} | {r['ratio']:.4f} | "
            f"{r['received']}/{r['frames']} {'yes' if r['intact'] else 'NO'} |"
        )
    table = "\n".join(lines)
    print(table)
    command = "glamr bench-player " + shlex.join(sys.argv[2:] if len(sys.argv) > 2 else [])
    if not args.no_write:
        body = (
            f"Window {args.window}; "
            "Fast DDS with glamr_ros/config/fastdds_profile.xml (SHM 32 MB + UDPv4 localhost).\n\n"
            "raw read = glamr_core.bagio.BagReader iterating the bag's message bytes (best of 3, "
            "warm cache); lockstep = `glamr play --lockstep --rate 0` to "
            "`glamr_ros.tools.frame_sink` "
            "(raw subscription, CRC-32 per frame, ack after each), frames/s between first and "
            "last arrival.\n\n" + table + "\n"
        )
        md, _js = write_report(args.out / "bench_player", TITLE, body, {"rows": rows},
                               command=command.strip(), config=args)  # fmt: skip
        print(f"wrote {md} and .json")
    return 0 if all(r["intact"] and r["received"] == r["frames"] for r in rows) else 1
