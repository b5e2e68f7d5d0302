"""Player start-up handshake (no topic's first messages lost), --loop, best-effort QoS.

Real processes over real DDS, each test in its own leased ROS domain (see
tests/ros/test_player_recorder.py for the helpers).
"""

from __future__ import annotations

import json
import os
import signal
import warnings
from contextlib import ExitStack
from pathlib import Path

import pytest

from glamr_core import bagio
from glamr_ros.graph import lockstep
from glamr_ros.graph.rosenv import RosEnv, lease_domain
from glamr_ros.tools.make_bag import COMPRESSED_TOPIC, GT_INFO_TOPIC
from tests.bag_helpers import IMAGE_TOPIC, write_image_bag
from tests.ros.test_player_recorder import _finish, _glamr, _start, env

__all__ = ["env"]  # the fixture, imported for the tests below
pytestmark = pytest.mark.ros
ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "bags" / "demo"


def _run_env(domain_id: int) -> dict[str, str]:
    """Environment of ROS processes in ``domain_id`` (as the ``env`` fixture's)."""
    child = RosEnv(domain_id).child_env()
    child["PYTHONPATH"] = os.pathsep.join([str(ROOT), child.get("PYTHONPATH", "")])
    return child


def _messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """topic -> [(log time, CDR bytes)] of a bag."""
    with bagio.BagReader(path) as bag:
        out: dict[str, list[tuple[int, bytes]]] = {t: [] for t in bag.topics}
        for m in bag.messages():
            out[m.topic].append((m.stamp_ns, bytes(m.data)))
    return out


def _same_cdr(recorded: bytes, sent: bytes) -> bool:
    """Fast DDS may pad a payload with up to 3 zero bytes (docs/bags.md, 'Bytes')."""
    pad = recorded[len(sent) :]
    return recorded[: len(sent)] == sent and len(pad) <= 3 and pad == b"\0" * len(pad)


def test_recorder_gets_every_message_of_every_topic_of_the_demo_bag_5_runs(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """All four topics of bags/demo (JPEG frames, camera_info, GT pose, the single /gt/info at
    the first stamp), recorder and player started together, 5 times: every message arrives.

    Before the start-up handshake the player waited only for the frame topic's subscriber and
    a recorder that matched camera_info / gt a few ms later lost their first messages.
    """
    duration = 2.0  # 20 frames per topic: the race is at the start
    with bagio.BagReader(DEMO) as bag:
        t0 = min(m.stamp_ns for m in bag.messages())
    source = {
        t: [(s, d) for s, d in msgs if s < t0 + duration * 1e9]
        for t, msgs in _messages(DEMO).items()
    }
    assert {t: len(m) for t, m in source.items()} == {
        COMPRESSED_TOPIC: 20, "/camera/camera_info": 20, "/gt/camera_pose": 20, GT_INFO_TOPIC: 1
    }  # fmt: skip
    # 5 runs at once, each in its own domain (quicker than one after the other, and a loaded
    # machine makes late discovery more likely)
    with ExitStack() as stack:
        runs = []
        for run in range(5):
            with_env = _run_env(stack.enter_context(lease_domain()).domain_id)
            out = tmp_path / f"out{run}"
            rec = _start(
                _glamr(
                    "record", "--out", str(out), "--lockstep", "--log-time", "header",
                    "--frame-topic", COMPRESSED_TOPIC,
                ),
                with_env,
            )  # fmt: skip
            play = _start(
                _glamr(
                    "play", str(DEMO), "--lockstep", "--rate", "0", "--duration", str(duration),
                    "--frame-topic", COMPRESSED_TOPIC,
                ),
                with_env,
            )  # fmt: skip
            runs.append((out, rec, play))
        for run, (out, rec, play) in enumerate(runs):
            code, out_text, err = _finish(play, 120)
            assert code == 0, (run, err)
            assert "20 frames in" in out_text
            code, rec_out, err = _finish(rec, 60)
            assert code == 0, (run, rec_out, err)
            got = _messages(out)
            counts = {t: len(m) for t, m in got.items()}
            assert counts == {t: len(m) for t, m in source.items()}, run
            for topic, sent in source.items():
                # header log times = the bag's (the headerless /gt/info: the first frame's)
                assert [s for s, _ in got[topic]] == [s for s, _ in sent], (run, topic)
                pairs = zip(got[topic], sent, strict=True)
                assert all(_same_cdr(r, s) for (_, r), (_, s) in pairs), (run, topic)


def test_player_waits_for_the_ready_consumers_and_names_them_on_timeout(
    tmp_path: Path, env: dict[str, str]
) -> None:
    write_image_bag(tmp_path / "in", 3, height=8, width=8)
    play = _start(
        _glamr(
            "play", str(tmp_path / "in"), "--lockstep", "--rate", "0", "--wait-timeout", "1.5"
        ),
        env,
    )  # fmt: skip
    code, _out, err = _finish(play, 60)
    assert code == 1
    assert f"only 0 of 1 consumer(s) declared ready on {lockstep.READY_TOPIC}" in err


def test_loop_replays_the_bag_with_the_same_stamps_until_the_recorder_has_enough(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """--loop --no-loop-restamp with a 7-frame bag, recorder --expected-frames 17: 7 + 7 + 3
    frames, stamps not shifted (each loop repeats the recorded header stamps), then Ctrl-C
    stops the player.

    (Log time = receive time here: with --log-time header the loops' messages would share log
    times and a reader, which orders by log time, would interleave them.)"""
    stamps = write_image_bag(tmp_path / "in", 7, fps=10.0, height=16, width=16)
    rec = _start(
        _glamr(
            "record", "--out", str(tmp_path / "out"), "--lockstep", "--expected-frames", "17",
        ),
        env,
    )  # fmt: skip
    play = _start(_glamr("play", str(tmp_path / "in"), "--lockstep", "--rate", "0", "--loop",
                         "--no-loop-restamp"), env)  # fmt: skip
    code, rec_out, err = _finish(rec, 60)
    assert code == 0, (rec_out, err)
    assert "17 frames out" in rec_out
    assert play.poll() is None  # still looping, waiting for acks nobody sends now
    play.send_signal(signal.SIGINT)
    code, out, err = _finish(play, 30)
    assert code == 130, (out, err)
    with bagio.BagReader(tmp_path / "out") as bag:
        got = [bagio.header_stamp_ns(bytes(m.data)) for m in bag.messages([IMAGE_TOPIC])]
    assert got == stamps + stamps + stamps[:3]


def test_loop_continues_the_stamps_by_default_one_frame_period_after_each_pass(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """--loop (loop_restamp on by default): every pass's header stamps, log times and /clock
    continue after the last pass's, offset by the pass's duration plus one frame period, so
    the 17 frames of 7 + 7 + 3 are one evenly spaced stream, recorded with header log times."""
    stamps = write_image_bag(tmp_path / "in", 7, fps=10.0, height=16, width=16)
    rec = _start(
        _glamr(
            "record", "--out", str(tmp_path / "out"), "--lockstep", "--expected-frames", "17",
            "--log-time", "header",
        ),
        env,
    )  # fmt: skip
    play = _start(_glamr("play", str(tmp_path / "in"), "--lockstep", "--rate", "0", "--loop"), env)
    code, rec_out, err = _finish(rec, 60)
    assert code == 0, (rec_out, err)
    play.send_signal(signal.SIGINT)
    code, out, err = _finish(play, 30)
    assert code == 130, (out, err)
    period = stamps[1] - stamps[0]
    offset = stamps[-1] - stamps[0] + period
    with bagio.BagReader(tmp_path / "out") as bag:
        msgs = list(bag.messages([IMAGE_TOPIC]))
    got = [bagio.header_stamp_ns(bytes(m.data)) for m in msgs]
    assert got == stamps + [s + offset for s in stamps] + [s + 2 * offset for s in stamps[:3]]
    assert got == [stamps[0] + i * period for i in range(17)]
    assert [m.stamp_ns for m in msgs] == got  # log time = header stamp, restamped too


def test_best_effort_player_and_recorder_count_drops_on_diagnostics(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """Live mode: --qos best_effort on both sides (the player is never slowed down by the
    recorder). The recorder's final /diagnostics status counts received and dropped frames
    (promised by the player's done message), which add up to the bag's; it exits 0."""
    n = 40
    write_image_bag(tmp_path / "in", n, fps=50.0, height=32, width=32)
    diag = tmp_path / "diag.json"
    listener = _start(["-m", "tests.ros.diag_listener", str(diag)], env)
    assert listener.stdout is not None
    assert listener.stdout.readline().strip() == "listening"
    rec = _start(
        _glamr("record", "--out", str(tmp_path / "out"), "--qos", "best_effort",
               "--topics", IMAGE_TOPIC, "--idle-timeout", "1.0"),
        env,
    )  # fmt: skip
    play = _start(
        _glamr("play", str(tmp_path / "in"), "--qos", "best_effort", "--wait-subscribers", "1",
               "--rate", "1.0"),
        env,
    )  # fmt: skip
    code, _out, err = _finish(play, 60)
    assert code == 0, err
    code, rec_out, rec_err = _finish(rec, 60)
    assert code == 0, (rec_out, rec_err)
    # longer than the listener's own deadline and watchdog: it always ends on its own, and a
    # failure shows its stderr (the watchdog's stacks, if it hung)
    code, out, err = _finish(listener, 70)
    assert "found" in out, (code, err)  # the recorder's final status reached a subscriber
    if code != 0:  # it hung after writing the status (node / context teardown): say where
        warnings.warn(f"diag_listener exited {code} after writing its status:\n{err}", stacklevel=1)
    status = json.loads(diag.read_text())
    values = status["values"]
    received = int(values[f"received {IMAGE_TOPIC}"])
    dropped = int(values[f"dropped {IMAGE_TOPIC}"])
    assert received + dropped == n
    assert f"{received} frames out" in rec_out
    # the played topic was offered best-effort (what the recorder's 'recording' line reports)
    assert f"recording {IMAGE_TOPIC} (sensor_msgs/msg/Image, best_effort)" in rec_err


def test_lockstep_refuses_best_effort(tmp_path: Path, env: dict[str, str]) -> None:
    write_image_bag(tmp_path / "in", 2, height=8, width=8)
    play = _start(_glamr("play", str(tmp_path / "in"), "--lockstep", "--qos", "best_effort"), env)
    code, _out, err = _finish(play, 60)
    assert code == 1
    assert "lockstep needs qos 'reliable'" in err


def test_headerless_only_topic_in_header_mode_without_lockstep(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """Handshake without lockstep (--ready-consumers 1): a bag of std_msgs/String only,
    recorded with --log-time header (no header stamp ever comes: receive times), all 3 kept."""
    store = bagio.typestore()
    with bagio.BagWriter(tmp_path / "in") as bag:
        bag.add_topic("/notes", "std_msgs/msg/String")
        for i in range(3):
            bag.write_msg("/notes", 1_700_000_000_000_000_000 + i, store.types[
                "std_msgs/msg/String"](data=f"note {i}"))  # fmt: skip
    rec = _start(_glamr("record", "--out", str(tmp_path / "out"), "--log-time", "header"), env)
    play = _start(
        _glamr("play", str(tmp_path / "in"), "--rate", "0", "--ready-consumers", "1"), env
    )
    code, _out, err = _finish(play, 60)
    assert code == 0, err
    code, rec_out, err = _finish(rec, 60)
    assert code == 0, (rec_out, err)
    with bagio.BagReader(tmp_path / "out") as bag:
        got = [bag.deserialize(m).data for m in bag.messages(["/notes"])]
    assert got == ["note 0", "note 1", "note 2"]


def test_done_message_reaches_a_consumer_that_subscribes_to_it_late(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """A consumer that declared ready but matches the done topic only 3 s later (a loaded
    machine's late discovery) still gets the done message: the player waits for the ready
    consumers on the done topic before it publishes and exits. Before, a 5-frame bag was
    played and the player gone before the subscription existed, and a recorder in that state
    waited forever (seen in a fresh-clone demo run)."""
    write_image_bag(tmp_path / "in", 5)
    listener = _start(["-m", "tests.ros.late_done_listener", IMAGE_TOPIC, "3.0", "10.0"], env)
    player = _start(
        _glamr("play", str(tmp_path / "in"), "--rate", "0", "--ready-consumers", "1"), env
    )
    code, _out, err = _finish(player, 60)
    assert code == 0, err
    lcode, lout, lerr = _finish(listener, 60)
    assert lcode == 0 and "done" in lout, lout + lerr


def test_pacing_holds_the_player_pace_window_frames_ahead_of_the_finished_ones(
    tmp_path: Path, env: dict[str, str]
) -> None:
    """--pace-topic with nothing ever finished there: 3 frames go out at once, then each
    further frame waits --pace-timeout (1.5 s) for progress before it is sent anyway, with one
    warning; all 7 frames arrive."""
    import time

    write_image_bag(tmp_path / "in", 7, fps=10.0, height=16, width=16)
    rec = _start(_glamr("record", "--out", str(tmp_path / "out"), "--expected-frames", "7"), env)
    t0 = time.monotonic()
    play = _start(
        _glamr("play", str(tmp_path / "in"), "--rate", "0", "--wait-subscribers", "1",
               "--pace-topic", "/glamr/finished", "--pace-type", "std_msgs/msg/Header",
               "--pace-window", "3", "--pace-timeout", "1.5"),
        env,
    )  # fmt: skip
    code, out, err = _finish(play, 120)
    wall = time.monotonic() - t0
    assert code == 0, (out, err)
    assert "7 frames in" in out
    assert err.count("pacing: nothing finished on /glamr/finished") == 1, err
    assert wall > 4 * 1.5, wall  # frames 4..7 each waited the timeout
    code, rec_out, rec_err = _finish(rec, 60)
    assert code == 0 and "7 frames out" in rec_out, (rec_out, rec_err)


@pytest.mark.parametrize("sink_qos", ["best_effort", "reliable"])
def test_player_waits_until_a_consumers_output_has_matched_the_consumers_that_declared_it(
    tmp_path: Path, env: dict[str, str], sink_qos: str
) -> None:
    """A stage's output must reach the next consumer from its first message, so the player
    waits until each consumer's published topic has matched the other consumers that declared
    it (their declarations carry their publishers' matched counts). A best-effort output and a
    best-effort reader: played, the sink gets every frame. A reliable reader, which never
    matches a best-effort writer: the player refuses to play and names the stage and topic
    (before, it played and the sink got nothing)."""
    write_image_bag(tmp_path / "in", 5, height=8, width=8)
    chain = _start(["-m", "tests.ros.chain_consumers", IMAGE_TOPIC, sink_qos, "5", "20"], env)
    player = _start(_glamr("play", str(tmp_path / "in"), "--rate", "0", "--ready-consumers", "2",
                           "--wait-timeout", "4"), env)  # fmt: skip
    code, _out, err = _finish(player, 60)
    ccode, cout, cerr = _finish(chain, 60)
    if sink_qos == "best_effort":
        assert code == 0, err
        assert ccode == 0 and "sink got 5" in cout, cout + cerr
    else:
        assert code == 1
        assert "/chain_stage: /chain/mid matched 0 of 1" in err, err
        assert ccode == 1, cout
