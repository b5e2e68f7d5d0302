"""Player -> recorder / frame sink over real DDS, each process separate, per-test domain."""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from glamr_core import bagio
from glamr_ros.graph.rosenv import PYTHON, RosEnv, lease_domain
from tests.bag_helpers import IMAGE_TOPIC, T0_NS, image_msg, write_image_bag

pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def env() -> Iterator[dict[str, str]]:
    """Environment of this test's ROS processes: own domain, localhost, logs in build/."""
    with lease_domain() as lease:
        child = RosEnv(lease.domain_id).child_env()
        child["PYTHONPATH"] = os.pathsep.join([str(ROOT), child.get("PYTHONPATH", "")])
        yield child


def _start(args: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [PYTHON, *args],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(proc: subprocess.Popen[str], timeout: float) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"{proc.args!r} timed out:\n{out}\n{err}")
    return proc.returncode, out, err


def _glamr(*args: str) -> list[str]:
    return ["-m", "glamr_ros.tools.cli", *args]


def test_lockstep_300_frames_reach_recorder_and_slow_sink_in_order_byte_identical(
    tmp_path: Path, env: dict[str, str]
) -> None:
    n = 300
    write_image_bag(tmp_path / "in", n)  # 640x480 rgb8
    with bagio.BagReader(tmp_path / "in") as bag:
        sent = [bytes(m.data) for m in bag.messages()]
    rec = _start(
        _glamr("record", "--out", str(tmp_path / "out"), "--topics", IMAGE_TOPIC, "--lockstep"),
        env,
    )
    # A consumer that needs 15 ms per frame: it must still get all of them.
    sink = _start(
        [
            "-m",
            "glamr_ros.tools.frame_sink",
            "--report",
            str(tmp_path / "sink.json"),
            "--delay",
            "0.015",
        ],
        env,
    )
    play = _start(
        _glamr("play", str(tmp_path / "in"), "--lockstep", "--rate", "0", "--consumers", "2"), env
    )
    code, out, err = _finish(play, 240)
    assert code == 0, err
    assert f"{n} frames in" in out
    code, rec_out, err = _finish(rec, 60)
    assert code == 0, err
    assert f"{n} frames out" in rec_out
    code, _out, err = _finish(sink, 60)
    assert code == 0, err

    with bagio.BagReader(tmp_path / "out") as bag:
        got = list(bag.messages())
    assert len(got) == n
    assert [bytes(m.data) for m in got] == sent  # every frame, in order, byte-identical
    report = json.loads((tmp_path / "sink.json").read_text())
    assert report["count"] == n
    assert report["crc32"] == [zlib.crc32(d) for d in sent]
    assert report["stamps_ns"] == sorted(report["stamps_ns"])
    # the recorded bag reads back with the mcap library too
    (mcap_file,) = (tmp_path / "out").glob("*.mcap")
    with mcap_file.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == n


def test_rate_1_publication_follows_recorded_stamps(tmp_path: Path, env: dict[str, str]) -> None:
    """Arrival times at a subscriber follow the bag's stamps: |error| p95 <= 20 ms, max <= 100 ms.

    Error of frame i = (arrival_i - stamp_i) - median over frames (the constant offset between
    the bag's clock and now is removed). Drops (frames that never arrived) are counted; with
    reliable QoS there must be none. Typical on an idle 2-core box: p50 0.6 ms, p95 5 ms; the
    bounds leave room for a machine shared with other jobs (frame period is 33 ms; playing
    without timing would be off by up to 3 s).
    """
    n, fps = 90, 30.0
    stamps = write_image_bag(tmp_path / "in", n, fps=fps)
    sink = _start(
        ["-m", "glamr_ros.tools.frame_sink", "--report", str(tmp_path / "sink.json"), "--no-ack"],
        env,
    )
    play = _start(_glamr("play", str(tmp_path / "in"), "--wait-subscribers", "1"), env)
    code, out, err = _finish(play, 60)
    assert code == 0, err
    code, _o, err = _finish(sink, 30)
    assert code == 0, err
    report = json.loads((tmp_path / "sink.json").read_text())
    drops = n - report["count"]
    offsets = [r - s for r, s in zip(report["recv_ns"], report["stamps_ns"], strict=True)]
    mid = statistics.median(offsets)
    errors_ms = sorted(abs(o - mid) / 1e6 for o in offsets)
    p95 = errors_ms[int(0.95 * (len(errors_ms) - 1))]
    print(
        f"rate 1.0: drops {drops}, |error| p50 {errors_ms[len(errors_ms) // 2]:.2f} ms, "
        f"p95 {p95:.2f} ms, max {errors_ms[-1]:.2f} ms; player: {out.strip()}"
    )
    assert drops == 0
    assert report["stamps_ns"] == stamps
    assert p95 <= 20.0
    assert errors_ms[-1] <= 100.0
    # the whole run took the bag's duration (not faster)
    span = (report["recv_ns"][-1] - report["recv_ns"][0]) / 1e9
    assert span == pytest.approx((stamps[-1] - stamps[0]) / 1e9, abs=0.05)


def test_topic_selection_remap_offset_and_duration(tmp_path: Path, env: dict[str, str]) -> None:
    stamps = write_image_bag(tmp_path / "in", 30, fps=10.0, height=24, width=32)
    sink = _start(
        [
            "-m",
            "glamr_ros.tools.frame_sink",
            "--topic",
            "/cam/img",
            "--report",
            str(tmp_path / "s.json"),
        ],
        env,
    )
    play = _start(
        _glamr(
            "play",
            str(tmp_path / "in"),
            "--topics",
            IMAGE_TOPIC,
            "--remap",
            f"{IMAGE_TOPIC}:=/cam/img",
            "--start-offset",
            "1.0",
            "--duration",
            "1.5",
            "--lockstep",
            "--rate",
            "0",
        ),
        env,
    )
    code, out, err = _finish(play, 60)
    assert code == 0, err
    assert "15 frames in (/cam/img: 15)" in out
    assert _finish(sink, 30)[0] == 0
    report = json.loads((tmp_path / "s.json").read_text())
    assert report["stamps_ns"] == stamps[10:25]


def _bad_bags(tmp_path: Path) -> dict[str, tuple[list[str], str]]:
    """case -> (glamr play arguments, expected text in stderr)."""
    write_image_bag(tmp_path / "ok", 10, height=24, width=32)
    (mcap,) = (tmp_path / "ok").glob("*.mcap")
    raw = mcap.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(raw[: len(raw) // 2])
    garbage = bytearray(raw)
    garbage[8:64] = b"\xff" * 56  # the header record
    (tmp_path / "corrupt.mcap").write_bytes(bytes(garbage))
    with bagio.BagWriter(tmp_path / "empty") as bag:
        bag.add_topic(IMAGE_TOPIC, "sensor_msgs/msg/Image")
    heads = [T0_NS + i * 33_000_000 for i in range(6)]
    heads[3], heads[4] = heads[4], heads[3]
    write_image_bag(tmp_path / "backwards", 6, height=8, width=8, header_stamps_ns=heads)
    store = bagio.typestore()
    with bagio.BagWriter(tmp_path / "yuv") as bag:
        bag.add_topic(IMAGE_TOPIC, "sensor_msgs/msg/Image")
        msg = image_msg(0, T0_NS, 4, 4)
        msg.encoding = "yuv422"  # type: ignore[attr-defined]
        bag.write(IMAGE_TOPIC, T0_NS, store.serialize_cdr(msg, "sensor_msgs/msg/Image"))
    return {
        "unsupported encoding": ([str(tmp_path / "yuv")], "unsupported image encoding 'yuv422'"),
        "missing": ([str(tmp_path / "nope")], "does not exist"),
        "truncated": ([str(tmp_path / "cut.mcap")], "truncated"),
        "corrupt": ([str(tmp_path / "corrupt.mcap")], "cannot read bag"),
        "empty": ([str(tmp_path / "empty")], "holds no messages"),
        "missing topic": (
            [str(tmp_path / "ok"), "--topics", "/camera/nope"],
            "not in bag",
        ),
        "non-monotonic": ([str(tmp_path / "backwards")], "stamps go backwards"),
    }


def test_bad_bags_give_a_clear_error_and_exit_1(tmp_path: Path, env: dict[str, str]) -> None:
    for case, (args, text) in _bad_bags(tmp_path).items():
        proc = subprocess.run(
            [PYTHON, *_glamr("play", *args, "--rate", "0")],
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 1, (case, proc.stdout, proc.stderr)
        assert "glamr play: error:" in proc.stderr and text in proc.stderr, (case, proc.stderr)
    # non-monotonic stamps can be played on purpose
    proc = subprocess.run(
        [
            PYTHON,
            *_glamr("play", str(tmp_path / "backwards"), "--rate", "0", "--allow-non-monotonic"),
        ],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "6 frames in" in proc.stdout


def test_recorder_refuses_an_existing_output(tmp_path: Path, env: dict[str, str]) -> None:
    (tmp_path / "out").mkdir()
    proc = subprocess.run(
        [PYTHON, *_glamr("record", "--out", str(tmp_path / "out"))],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1
    assert "exists already" in proc.stderr


def test_record_all_topics_with_a_custom_type_then_sigint_finalises(
    tmp_path: Path, env: dict[str, str]
) -> None:
    store = bagio.typestore()
    t = store.types
    stamps = write_image_bag(tmp_path / "img", 20, fps=10.0, height=24, width=32)
    with bagio.BagReader(tmp_path / "img") as src, bagio.BagWriter(tmp_path / "in") as bag:
        bag.add_topic(IMAGE_TOPIC, "sensor_msgs/msg/Image")
        bag.add_topic("/humans/bodies/tracked", "hri_msgs/msg/IdsList")
        for i, msg in enumerate(src.messages()):
            bag.write(IMAGE_TOPIC, msg.stamp_ns, msg.data)
            if i >= 15:  # the custom topic starts 1.5 s in (time to discover it on a busy box)
                sec, nsec = divmod(stamps[i], 1_000_000_000)
                ids = t["hri_msgs/msg/IdsList"](
                    header=t["std_msgs/msg/Header"](
                        stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=""
                    ),
                    ids=[f"p{i}"],
                )
                bag.write_msg("/humans/bodies/tracked", stamps[i] + 1, ids)
    rec = _start(_glamr("record", "--out", str(tmp_path / "out"), "--no-stop-on-done"), env)
    play = _start(_glamr("play", str(tmp_path / "in"), "--wait-subscribers", "1"), env)
    code, _out, err = _finish(play, 60)
    assert code == 0, err
    time.sleep(1.0)
    rec.send_signal(signal.SIGINT)
    code, rec_out, err = _finish(rec, 30)
    assert code == 0, err
    assert "20 frames out" in rec_out, (rec_out, err)
    with bagio.BagReader(tmp_path / "out") as bag:
        assert set(bag.topics) == {IMAGE_TOPIC, "/humans/bodies/tracked"}
        assert bag.topics["/humans/bodies/tracked"].msgcount == 5, (rec_out, err)
        assert "string[] ids" in bag.msgdef("/humans/bodies/tracked")
    (mcap_file,) = (tmp_path / "out").glob("*.mcap")
    with mcap_file.open("rb") as f:
        decoded = [
            d.ids
            for _s, ch, _m, d in make_reader(
                f, decoder_factories=[DecoderFactory()]
            ).iter_decoded_messages()
            if ch.topic == "/humans/bodies/tracked"
        ]
    assert decoded == [[f"p{i}"] for i in range(15, 20)]
