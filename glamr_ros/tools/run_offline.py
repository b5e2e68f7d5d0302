"""``glamr run BAG --out DIR``: replay a recorded bag through the real GLAMR graph, offline.

The graph is glamr_ros/launch/glamr_graph.yaml (separate processes, or ``--composed`` in one),
started in its own ROS domain with the project's launcher. An image bag goes through all four
stages; an observation-level bag (``/glamr/observations``, no images, e.g. the synthetic
benchmark's) starts at stage II. The player is started only once every stage node and the
recorder are subscribed to their inputs, plays in lockstep with the first stage (nothing lost,
whatever the machine's speed); when the optimizer announces the end of its stream
(/glamr/stream_end) and every committed frame has been seen, the recorder is stopped.

Writes to DIR:

| file | content |
|---|---|
| outputs/ | MCAP bag of the graph's topics (world poses, camera pose and path, markers, TF, |
|          | REP-155, the intermediate stage topics, /diagnostics) |
| summary.json | frames in / out, missing frames, people, timings; the camera rotation error |
|              | when the bag has /gt/camera_pose, metrics when it has /gt/humans; ``world``: |
|              | figures without ground truth (glamr_core.figures: camera centre travel, |
|              | reprojection vs stage I, farthest person, feet vs ground plane, rotation gaps, |
|              | the people's speed and jumps) and its warnings |
| top_down.png | people's and the camera's trajectories from above |
| overlay.mp4 (or .avi) | the reprojected bodies on the images (black canvas for observation bags) |
| logs/ | every node's log |

``--batch`` runs the non-causal reference (glamr_core.stages.run_batch) in process on the
stage I observations (from the bag, or from a causal run's /glamr/observations) and writes the
same files, with ``outputs/`` holding /humans/global_poses and /glamr/camera_pose.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from glamr_core import bagio, config, msgconv
from glamr_core.errors import BagError, GlamrError, GraphError
from glamr_core.paths import repo_root
from glamr_core.types import CameraIntrinsics, FrameWorldPoses
from glamr_ros.graph import lockstep
from glamr_ros.tools import preflight

if TYPE_CHECKING:
    from glamr_core.figures import Stage1Record

GRAPH_FILE = Path(__file__).resolve().parents[1] / "launch" / "glamr_graph.yaml"
IMAGE_TOPICS = ("/camera/image_raw/compressed", "/camera/image_raw")
OBS_TOPIC = "/glamr/observations"
CAMERA_MOTION_TOPIC = "/glamr/camera_motion"
HUMANS_TOPIC = "/humans/global_poses"
CAMERA_TOPIC = "/glamr/camera_pose"
RESPAWN_UPSTREAM_GONE_S = 300.0
"""With --respawn: how long a stage waits for an upstream that is gone (being restarted) before
it ends its stream; the default 20 s was shorter than a restart on a loaded machine (a torch
node's start-up took 29 s under load 25), so the restarted node's outputs reached nobody."""
PLAYER_START_TIMEOUT_S = 600.0
"""How long the player, started beside the stages, waits for them to declare ready: glamr run
waits up to 120 s per stage itself and stops the player if one fails."""
DEFAULT_MAX_LOSS = 0.05
"""Share of the input frames that may be lost before ``glamr run`` exits 1."""
INTERRUPT_SUMMARY_FRAMES = 300
"""After an interrupt: the per-frame figures cover the last this many committed frames. Reading
and scoring cost about 20 ms per frame (10 people, the 2-core machine), so a 30-minute run
summarised in full would take minutes after Ctrl-C; the counts still cover every frame."""
RUN_CONSUMER_ID = "/glamr_run"
"""Id of ``glamr run``'s own ready declaration (its subscriptions to the committed outputs)."""
STAGE_INPUTS = {
    "tracker_hmr": None,  # filled with the image topic
    "infiller": "/glamr/observations",
    "traj_pred": "/glamr/body_motion",
    "optimizer": "/glamr/trajectories",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``glamr run``."""
    parser.add_argument("bag", type=Path, help="input bag (images, or /glamr/observations)")
    parser.add_argument("--out", type=Path, required=True, help="output folder (new or empty)")
    parser.add_argument("--batch", action="store_true", help="the non-causal reference instead")
    parser.add_argument("--composed", action="store_true", help="all nodes in one process")
    parser.add_argument("--param", action="append", default=[], metavar="NODE.NAME:=VALUE",
                        help="set a node parameter, e.g. infiller.method:=linear")  # fmt: skip
    parser.add_argument("--respawn", action="store_true", help="restart stage nodes that die "
                        "(their downstream then waits up to common upstream_gone_s "
                        f"{RESPAWN_UPSTREAM_GONE_S:g} s for them)")  # fmt: skip
    parser.add_argument("--respawn-delay", type=float, default=1.0, metavar="S",
                        help="with --respawn: seconds before a restart (default %(default)g)")
    parser.add_argument("--no-video", action="store_true", help="skip the overlay video")
    parser.add_argument("--timeout", type=float, default=3600.0, help="give up after s")
    parser.add_argument("--max-loss", type=float, default=DEFAULT_MAX_LOSS, metavar="SHARE",
                        help="exit 1 when more than this share of the frames was lost "
                        f"(rejected, dropped, missing; default {DEFAULT_MAX_LOSS:g})")  # fmt: skip
    parser.add_argument("--max-gap", type=float, default=preflight.MAX_GAP_S, metavar="S",
                        help="a header stamp step larger than this (s) is a discontinuity: "
                        "tracks are cut there (default %(default)g)")  # fmt: skip
    parser.add_argument("--interrupt-summary-frames", type=int, default=INTERRUPT_SUMMARY_FRAMES,
                        metavar="N", help="after Ctrl-C / SIGTERM, the figures, top_down.png and "
                        "overlay video cover the last N committed frames (all counts cover every "
                        "frame), so the run still ends in seconds; 0: all frames "
                        "(default %(default)d)")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar / node output")


# -- the bag ---------------------------------------------------------------------------------


class BagInfo:
    """What ``glamr run`` needs to know about the input bag."""

    def __init__(self, path: Path, max_gap_s: float = preflight.MAX_GAP_S) -> None:
        with bagio.BagReader(path) as bag:
            topics = dict(bag.topics)
            self.image_topic = next((t for t in IMAGE_TOPICS if t in topics), None)
            self.frame_topic = self.image_topic or (OBS_TOPIC if OBS_TOPIC in topics else None)
            if self.frame_topic is None:
                raise BagError(
                    f"{path} has neither images ({', '.join(IMAGE_TOPICS)}) nor {OBS_TOPIC}: "
                    "record a camera (glamr make-bag) or stage I observations (glamr make-synth)"
                )
            self.check = preflight.check_bag(bag, self.frame_topic, max_gap_s)
            self.frames = self.check.frames
            self.stamps = self.check.stamps  # header stamps: what the outputs carry
            self.topics = topics
        self.path = path

    @property
    def duration_s(self) -> float:
        """The bag's duration from its frame stamps, less the discontinuities (stamp gaps
        larger than ``max_gap_s``) and steps backwards."""
        n = len(self.stamps)
        if n < 2:
            return 0.0
        steps = np.diff(np.asarray(self.stamps, dtype=np.float64)) / 1e9
        keep = (steps > 0.0) & (steps <= float(self.check.max_gap_s))
        return float(steps[keep].sum()) * n / (n - 1)


def _parse_params(items: list[str]) -> dict[str, dict[str, Any]]:
    """``--param`` items as ``{node: {name: value}}``, every name and value checked against
    the nodes' parameters before anything starts (glamr_ros.graph.params.check_overrides)."""
    overrides = config.parse_overrides(items)
    check_params(overrides)
    return overrides


def check_params(overrides: dict[str, dict[str, Any]]) -> config.GlamrConfig:
    """The GlamrConfig of ``--param`` overrides (ConfigError for an unknown node or name, or
    a value of the wrong type)."""
    from glamr_ros.graph import params
    from glamr_ros.tools.bag_player import PlayerConfig
    from glamr_ros.tools.recorder import RecorderConfig

    return params.check_overrides(overrides, {"bag_player": PlayerConfig,
                                              "recorder": RecorderConfig})  # fmt: skip


def graph_description(
    info: BagInfo, out_bag: Path, run_dir: Path, composed: bool, respawn: bool,
    overrides: dict[str, dict[str, Any]], respawn_delay: float = 1.0,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, str]]:  # fmt: skip
    """(stage graph + recorder, player alone, launch arguments) from glamr_graph.yaml."""
    data = yaml.safe_load(GRAPH_FILE.read_text())
    nodes = data["nodes"]
    if info.image_topic is None:
        nodes = [n for n in nodes if n["name"] != "tracker_hmr"]
    player = next(n for n in nodes if n["name"] == "bag_player")
    graph_nodes = [n for n in nodes if n["name"] != "bag_player"]
    for n in [*graph_nodes, player]:
        if n["name"] in overrides:
            n.setdefault("parameters", {}).update(overrides[n["name"]])
        if n["name"] in STAGE_INPUTS:
            n["respawn_delay"] = respawn_delay
    recorder = next(n for n in graph_nodes if n["name"] == "recorder")
    recorder["parameters"]["max_idle"] = 0.0  # glamr run stops it
    # pace the player on the committed frames too: a stage slower than the (acking) first
    # one would otherwise queue without bound (seen in the 30-minute soak: stage IV)
    player.setdefault("parameters", {}).setdefault("pace_topic", HUMANS_TOPIC)
    # it starts beside the stages (run_graph) and waits for them as long as glamr run does
    player["parameters"].setdefault("start_timeout", PLAYER_START_TIMEOUT_S)
    graph = dict(data, nodes=graph_nodes, mode="composed" if composed else "processes")
    play = dict(data, nodes=[player], mode="processes")
    args = {
        "bag": str(info.path), "out": str(out_bag), "run_dir": str(run_dir),
        "frame_topic": info.frame_topic or "", "infiller_acks": str(info.image_topic is None),
        "respawn": str(respawn and not composed).lower(),
        # the stages + the recorder declare readiness, and glamr run's own subscriptions
        "ready": str(len(graph_nodes) + 1),
    }  # fmt: skip
    args["infiller_acks"] = args["infiller_acks"].lower()
    return graph, play, args


# -- running ---------------------------------------------------------------------------------


class _Progress:
    def __init__(self, total: int, quiet: bool) -> None:
        self.total, self.quiet = total, quiet
        self.t0 = time.monotonic()
        self._last = 0.0

    def show(self, n: int, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        if not force and now - self._last < 0.25:
            return
        self._last = now
        frac = n / max(self.total, 1)
        bar = "#" * int(30 * frac)
        rate = n / max(now - self.t0, 1e-6)
        sys.stderr.write(f"\r[{bar:<30}] {n}/{self.total} frames  {rate:.1f} frames/s")
        sys.stderr.flush()
        if force:
            sys.stderr.write("\n")


class _Signals:
    """SIGINT and SIGTERM of ``glamr run``: the first one stops the run cleanly (raised as
    KeyboardInterrupt where the run can stop, remembered otherwise), a second one hurries the
    stop (SIGTERM / SIGKILL to the nodes at once) instead of aborting the clean-up half-way."""

    def __init__(self) -> None:
        self.received: list[int] = []
        self.launches: list[Any] = []
        self.can_raise = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        import signal

        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, old in self._old.items():
            signal.signal(sig, old)

    def _handler(self, signum: int, frame: Any) -> None:
        self.received.append(signum)
        if len(self.received) > 1:
            for launch in self.launches:
                launch.hurry()
            return
        if self.can_raise:
            self.can_raise = False
            raise KeyboardInterrupt

    @property
    def name(self) -> str:
        import signal

        return signal.Signals(self.received[0]).name if self.received else ""

    @property
    def exit_status(self) -> int:
        import signal

        return 128 + (self.received[0] if self.received else signal.SIGINT)


def run_graph(
    info: BagInfo, out: Path, args: argparse.Namespace, signals: _Signals | None = None
) -> dict[str, Any]:
    """Run the graph over the bag; returns timing facts. Raises GraphError on failure."""
    from diagnostic_msgs.msg import DiagnosticArray
    from glamr_msgs.msg import HumanPoseArray
    from std_msgs.msg import String

    from glamr_ros.graph.launcher import Launch, parse_launch
    from glamr_ros.graph.session import RELIABLE, RosGraph
    from glamr_ros.nodes.stage_node import STREAM_END_TOPIC, _end_sub_qos

    signals = signals or _Signals()
    out_bag = out / "outputs"
    overrides = _parse_params(args.param)
    for name in STAGE_INPUTS:  # the stamp gap that is a discontinuity (--max-gap)
        overrides.setdefault(name, {}).setdefault("max_gap_s", float(args.max_gap))
        if args.respawn:  # a restarted upstream must find its downstream still there
            overrides[name].setdefault("upstream_gone_s", RESPAWN_UPSTREAM_GONE_S)
    graph_d, play_d, largs = graph_description(
        info, out_bag, out / "run_state", args.composed, args.respawn, overrides,
        float(getattr(args, "respawn_delay", 1.0)),
    )
    echo = None if args.quiet else sys.stderr
    log_dir = out / "logs"
    g = RosGraph(parse_launch(graph_d, largs), log_dir / "graph", echo=None, cwd=repo_root())
    timings: dict[str, Any] = {"stage_ends": {}, "stages": {}}
    t_start = time.monotonic()
    end: dict[str, int] = timings["stage_ends"]
    stages: dict[str, dict[str, str]] = timings["stages"]
    lock = threading.Condition()

    def on_end(msg: Any) -> None:
        with lock:
            end.update(msgconv_counts(msg.data))
            lock.notify_all()

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name.lstrip("/") in STAGE_INPUTS:
                vals = {kv.key: kv.value for kv in st.values}
                vals["message"] = st.message
                stages[st.name.lstrip("/")] = vals

    inputs: dict[int, float] = {}
    first_in: list[float] = []
    t_first = t_play = t_start
    arrivals: list[float] = []
    player: Any = None
    humans: Any = None
    signals.can_raise = True
    try:
        signals.launches.append(g)
        g.start()
        assert g.launch is not None
        signals.launches[-1] = g.launch
        # the committed frames' stamps only (a long run must not keep every message)
        humans = g.subscribe(HUMANS_TOPIC, HumanPoseArray, keep=bagio.header_stamp_ns, raw=True)
        timings["tails"] = _keep_tails(g, info, int(getattr(args, "interrupt_summary_frames", 0)))
        g.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        latency = bool(getattr(args, "latency", False))
        if info.frame_topic is not None:
            # the frames as the player publishes them: the first one's arrival starts
            # processing_s; with --latency every stamp's arrival is kept. Declared below, so the
            # player's handshake waits for this subscription too and none is missed.
            from glamr_ros.tools.bag_player import _msg_class

            def on_input(data: bytes) -> None:
                now = time.monotonic()
                if not first_in:
                    first_in.append(now)
                if latency:
                    inputs[bagio.header_stamp_ns(data)] = now

            ftype = _msg_class(info.topics[info.frame_topic].msgtype)
            g.node.create_subscription(ftype, info.frame_topic, on_input, RELIABLE, raw=True)
        g.node.create_subscription(String, STREAM_END_TOPIC, on_end, _end_sub_qos())
        # glamr run's own subscriptions declare too: a matched count is only a number, so an
        # undeclared reader of /humans/global_poses (this one) could stand in for the recorder
        # in the player's check of stage IV's output (lockstep, start-up handshake). A declared
        # consumer also takes the player's done message (the player waits for every declared
        # consumer to match it): its counts go into the summary.

        def on_done(msg: Any) -> None:
            timings["player_done"] = lockstep.decode_done(msg.data)

        g.node.create_subscription(String, lockstep.DONE_TOPIC, on_done, lockstep.done_qos())
        # the player starts beside the stages: its imports and bag opening overlap their model
        # loading, and its start-up handshake holds the first frame until every stage, the
        # recorder and this process declared ready and every stage output has matched its
        # readers, the recorder included (lockstep.ALL_TOPICS; start_timeout,
        # graph_description)
        assert g.env is not None
        player = Launch(parse_launch(play_d, largs), g.env, log_dir=log_dir / "player",
                        echo=None, cwd=repo_root())  # fmt: skip
        signals.launches.append(player)
        t_play = time.monotonic()
        player.start()
        names = [n["name"] for n in graph_d["nodes"] if n["name"] in STAGE_INPUTS]
        for name in names:
            topic = STAGE_INPUTS[name] or info.image_topic
            assert topic is not None
            _wait_subscribed(g, topic, name, 120.0)
        _wait_subscribed(g, HUMANS_TOPIC, "recorder", 60.0)
        lockstep.ReadyDeclarer(g.node, RUN_CONSUMER_ID).declare()
        progress = _Progress(info.frames, args.quiet)
        try:
            _follow(g, player, humans, progress, lock, end, t_start, args)
        except KeyboardInterrupt:
            # Ctrl-C / SIGTERM: stop the graph cleanly and keep what was committed (run()
            # reports it); a second one hurries the stop
            _warm_summary_imports()
            timings["interrupted"] = True
            timings["signal"] = signals.name or "SIGINT"
            print(f"\nglamr run: interrupted ({signals.name or 'SIGINT'}); stopping the graph "
                  "(Ctrl-C again to stop it at once)", file=sys.stderr)  # fmt: skip
        signals.can_raise = False
        progress.show(len(humans.messages), force=True)
        t_first = first_in[0] if first_in else t_play
        timings["startup_s"] = t_first - t_start
        timings["processing_s"] = time.monotonic() - t_first
        timings["player_start_s"] = t_first - t_play
        arrivals = list(humans.arrival)
        if inputs:
            stamps = list(humans.messages)
            timings["latency_s"] = [
                a - inputs[s] for s, a in zip(stamps, arrivals, strict=True) if s in inputs
            ]
        if not signals.received:
            time.sleep(1.0)  # let the recorder write the last messages of the other topics
    finally:
        signals.can_raise = False
        if player is not None:
            player.stop("run finished")
        rc = g.stop()
    if humans is not None:  # after the stop: what the graph committed while stopping counts
        timings["committed_stamps"] = list(humans.messages)
    if echo is not None:
        for name in [p.name for p in g.launch.processes] if g.launch else []:
            for line in g.lines(name)[-3:]:
                print(f"[{name}] {line}", file=echo)
    timings["graph_exit_status"] = rc
    timings["first_output_s"] = arrivals[0] - t_first if arrivals else None
    return timings


TAIL_MARGIN = 400
"""Stage I's messages kept beyond the summary window: they run ahead of the committed frames by
the graph's lag and its queues (the player is paced 150 frames ahead of stage IV's output)."""


def _keep_tails(g: Any, info: BagInfo, n: int) -> dict[str, deque[bytes]]:
    """Subscribe (raw CDR) to what an interrupted run's summary needs and keep only the newest
    messages: ``n`` committed frames and camera poses, ``n`` + TAIL_MARGIN of stage I's
    observations and camera measurements. An interrupt is then summarised from memory, in the
    same time after one minute or ten hours (no outputs bag to open and search)."""
    from geometry_msgs.msg import PoseStamped
    from glamr_msgs.msg import CameraMotion, HumanPoseArray, PersonObservationArray

    from glamr_ros.graph.session import RELIABLE

    tails: dict[str, deque[bytes]] = {}
    if n <= 0:
        return tails
    # a frame's camera pose goes out before its HumanPoseArray: keep a few more of them, or the
    # oldest kept frame could lack its pose
    for topic, cls, depth in ((HUMANS_TOPIC, HumanPoseArray, n),
                              (CAMERA_TOPIC, PoseStamped, n + 10),
                              (OBS_TOPIC, PersonObservationArray, n + TAIL_MARGIN),
                              (CAMERA_MOTION_TOPIC, CameraMotion, n + TAIL_MARGIN)):  # fmt: skip
        dq: deque[bytes] = deque(maxlen=depth)
        tails[topic] = dq

        def keep(data: bytes, dq: deque[bytes] = dq) -> None:  # rclpy needs a signature
            dq.append(data)

        g.node.create_subscription(cls, topic, keep, RELIABLE, raw=True)
    return tails


def _from_tails(tails: dict[str, deque[bytes]]
                ) -> tuple[list[FrameWorldPoses], Stage1Record]:  # fmt: skip
    """The kept committed frames (with their camera poses) and stage I's record of them."""
    from glamr_core.figures import stage1_from_msgs
    from glamr_core.synth.bags import world_poses_from_msgs

    store = bagio.typestore()
    types = {HUMANS_TOPIC: "glamr_msgs/msg/HumanPoseArray",
             CAMERA_TOPIC: "geometry_msgs/msg/PoseStamped",
             OBS_TOPIC: "glamr_msgs/msg/PersonObservationArray",
             CAMERA_MOTION_TOPIC: "glamr_msgs/msg/CameraMotion"}  # fmt: skip

    def decoded(topic: str, since: int | None = None) -> list[Any]:
        out = []
        for data in list(tails.get(topic, ())):
            if since is None or bagio.header_stamp_ns(data) >= since:
                with contextlib.suppress(Exception):  # a message the stages rejected
                    out.append(store.deserialize_cdr(bytes(data), types[topic]))
        return out

    frames = world_poses_from_msgs(decoded(HUMANS_TOPIC), decoded(CAMERA_TOPIC))
    since = min((f.stamp_ns for f in frames), default=None)
    return frames, stage1_from_msgs(decoded(OBS_TOPIC, since),
                                    decoded(CAMERA_MOTION_TOPIC, since))


def _warm_summary_imports() -> None:
    """Import what the summary needs (matplotlib, the figures) in a thread while the graph
    stops after an interrupt: about a second of the time to the end, at no cost."""

    def imports() -> None:
        import importlib

        for name in ("glamr_core.synth.bags", "glamr_core.figures", "glamr_core.report",
                     "matplotlib.pyplot"):  # fmt: skip
            with contextlib.suppress(Exception):
                if name == "matplotlib.pyplot":
                    importlib.import_module("matplotlib").use("Agg")
                importlib.import_module(name)

    threading.Thread(target=imports, name="summary-imports", daemon=True).start()


def _follow(
    g: Any, player: Any, humans: Any, progress: _Progress, lock: threading.Condition,
    end: dict[str, int], t_start: float, args: argparse.Namespace,
) -> None:  # fmt: skip
    """Wait until the graph has committed every frame it promised (raises GraphError)."""
    while True:
        g.check_alive()
        rc = player.poll()
        if rc is not None and rc != 0:
            raise GraphError(f"the bag player failed (exit {rc})\n{_tail(player)}")
        n = len(humans.messages)
        progress.show(n)
        with lock:
            promised = end.get(HUMANS_TOPIC)
        if promised is not None and n >= promised:
            break
        if time.monotonic() - t_start > args.timeout:
            raise GraphError(f"no end after {args.timeout} s ({n} frames out)")
        time.sleep(0.05)


def msgconv_counts(text: str) -> dict[str, int]:
    from glamr_ros.graph.lockstep import decode_done

    return decode_done(text)


def _tail(launch: Any) -> str:
    return "\n".join(f"  {line}" for p in launch.processes for line in p.lines[-20:])


def _wait_subscribed(g: Any, topic: str, node_name: str, timeout: float) -> None:
    def ok() -> bool:
        return any(i.node_name == node_name for i in g.node.get_subscriptions_info_by_topic(topic))

    g.wait_until(ok, timeout, f"{node_name} subscribed to {topic}")


# -- results ---------------------------------------------------------------------------------


def _intrinsics(bag: Path, info: BagInfo) -> CameraIntrinsics | None:
    with bagio.BagReader(bag) as r:  # the first message that decodes (frames may not)
        if OBS_TOPIC in r.topics:
            for m in r.messages([OBS_TOPIC]):
                with contextlib.suppress(GlamrError, ValueError):
                    return msgconv.msg_to_observations(r.deserialize(m)).intrinsics
        if "/camera/camera_info" in r.topics:
            for m in r.messages(["/camera/camera_info"]):
                with contextlib.suppress(GlamrError, ValueError):
                    return msgconv.camera_info_to_intrinsics(r.deserialize(m))
    return None


def _images(info: BagInfo, span: tuple[int, int] | None = None) -> Any:
    """The input images as (stamp_ns, BGR), or only those stamped within ``span``."""
    topic = info.image_topic
    if topic is None:
        return None
    from glamr_core import imageconv

    def gen() -> Any:
        with bagio.BagReader(info.path) as r:
            for m in r.messages([topic]):
                if span is not None and not span[0] <= bagio.header_stamp_ns(m.data) <= span[1]:
                    continue
                msg = r.deserialize(m)
                if topic.endswith("compressed"):
                    img = imageconv.compressed_to_array(msg, "bgr8")
                else:
                    img = imageconv.convert_color(imageconv.image_to_array(msg),
                                                  str(msg.encoding), "bgr8")  # fmt: skip
                yield msgconv.stamp_ns_of(msg), img

    return gen


def gt_camera_rotations(path: Path) -> dict[int, np.ndarray]:
    """/gt/camera_pose rotations by stamp (empty when the bag has none)."""
    out: dict[int, np.ndarray] = {}
    with bagio.BagReader(path) as r:
        if "/gt/camera_pose" not in r.topics:
            return out
        for m in r.messages(["/gt/camera_pose"]):
            msg = r.deserialize(m)
            out[msgconv.stamp_ns_of(msg)] = msgconv.pose_stamped_to_matrix(msg)[:3, :3]
    return out


def summarise(
    info: BagInfo, frames: list[FrameWorldPoses], timings: dict[str, Any], method: str,
    window: dict[str, Any] | None = None, committed_stamps: list[int] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The summary JSON (see the module docstring). ``frames``: every committed frame, or with
    ``window`` (``{"frames", "of", "why"}``) only the last ones; the counts then come from
    ``committed_stamps`` (every committed frame's stamp) and the window's total."""
    from glamr_core.report import camera_rotation_errors

    idx = [f.frame_index for f in frames]
    stamps = {f.stamp_ns for f in frames} if committed_stamps is None else set(committed_stamps)
    missing = [i for i, s in enumerate(info.stamps) if s not in stamps]
    people: dict[str, dict[str, int]] = {}
    for f in frames:
        for h in f.humans:
            p = people.setdefault(h.track_id, {"frames": 0, "observed": 0})
            p["frames"] += 1
            p["observed"] += int(h.observed)
    s: dict[str, Any] = {
        "bag": str(info.path), "method": method, "frames_in": info.frames,
        "frames_out": len(frames), "committed": sum(1 for f in frames if f.committed),
        "missing_frames": missing, "duplicate_frames": len(idx) - len(set(idx)),
        "people": people, "bag_duration_s": info.duration_s, "timings": timings,
        "input_check": info.check.as_dict(), "lost": _loss(info, missing, timings),
    }  # fmt: skip
    if window is not None:  # counts over every frame, the per-frame figures over the window
        s["frames_out"] = window["of"]
        s["committed"] = window["of"] - len(frames) + s["committed"]
        s["figures_over"] = window
    proc = timings.get("processing_s")
    if proc:
        s["throughput_fps"] = s["frames_out"] / proc
        s["real_time_factor"] = info.duration_s / proc if info.duration_s else None
    gt = gt_camera_rotations(info.path)
    common = [f for f in frames if f.stamp_ns in gt]
    if len(common) >= 2:
        err = camera_rotation_errors([f.T_world_cam for f in common],
                                     [gt[f.stamp_ns] for f in common])  # fmt: skip
        s["camera_rotation_error_deg"] = {
            "median": float(np.median(err)), "mean": float(err.mean()),
            "max": float(err.max()), "frames": len(common),
        }  # fmt: skip
    if "/gt/humans" in info.topics:
        from glamr_core.evaluation import score_sequence
        from glamr_core.synth.bags import read_sequence_bag

        try:
            seq = read_sequence_bag(info.path)
        except GlamrError as err:  # e.g. observations that do not decode (rejected in the run)
            s["metrics"] = {"error": str(err)}
            return s
        fps = float(seq.info.get("fps", 30.0)) if seq.info else 30.0
        sc = score_sequence(info.path.name, [frames], seq.ground_truth, fps)
        s["metrics"] = {k: (None if not np.isfinite(v) else float(v))
                        for k, v in sc.total.values.items()}  # fmt: skip
    return s


def _loss(info: BagInfo, missing: list[int], timings: dict[str, Any]) -> dict[str, Any]:
    """How many of the input frames (distinct stamps: a repeated stamp is one frame sent
    twice) have no committed output, and why, from the stages' last /diagnostics."""
    missing_stamps = {info.stamps[i] for i in missing}
    of = max(info.check.unique_stamps, 1)
    why = [f"the run failed: {timings['error']}"] if timings.get("error") else []
    for name, vals in timings.get("stages", {}).items():
        for key in ("rejected", "drops"):
            if vals.get(key, "0") not in ("0", ""):
                reason = f": {vals['message'][:120]}" if key == "rejected" else ""
                why.append(f"{vals[key]} {key} by {name}{reason}")
    if info.check.duplicates:
        why.append(f"{info.check.duplicates} duplicate stamps dropped (not counted as lost)")
    if not why and missing_stamps:
        why.append("missing downstream" + _stage_counts(timings))
    return {"frames": len(missing_stamps), "of": of, "share": len(missing_stamps) / of,
            "why": "; ".join(why)}  # fmt: skip


def _stage_counts(timings: dict[str, Any]) -> str:
    """Where frames went missing with nothing rejected or dropped: each stage's frames in / out
    by its last /diagnostics, and how many committed frames this run's own subscription got."""
    stages = timings.get("stages", {})
    parts = [f"{name} {vals.get('frames_in', '?')} in / {vals.get('frames_out', '?')} out"
             for name, vals in stages.items()]  # fmt: skip
    got = timings.get("committed_received", "?")
    return (f" (last diagnostics: {', '.join(parts) or 'none'}; {got} committed frames reached "
            "glamr run's own subscription)")


def write_reports(
    info: BagInfo, out: Path, frames: list[FrameWorldPoses], summary: dict[str, Any],
    video: bool,
) -> None:  # fmt: skip
    from glamr_core.report import plot_top_down, write_overlay_video

    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_top_down(frames, out / "top_down.png", f"{info.path.name}: {summary['method']}")
    intr = _intrinsics(info.path, info)
    if video and intr is not None:
        fps = len(info.stamps) / max(info.duration_s, 1e-9) if info.duration_s else 10.0
        span = None  # a summary window: the video covers its frames' stamps only
        if "figures_over" in summary and frames:
            span = (min(f.stamp_ns for f in frames), max(f.stamp_ns for f in frames))
        p = write_overlay_video(frames, intr, _images(info, span), out / "overlay.mp4", fps)
        summary["video"] = str(p) if p else None
        (out / "summary.json").write_text(json.dumps(summary, indent=2))


def _prepare_out(out: Path) -> None:
    """Create the (new or empty) output folder; GraphError with a one-line reason if not."""
    if out.exists() and not out.is_dir():
        raise GraphError(f"--out {out} is a file: give a folder (new or empty)")
    if out.is_dir() and any(out.iterdir()):
        raise GraphError(f"{out} is not empty: give a new output folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".glamr_write_check"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise GraphError(f"cannot write the output folder {out}: {err.strerror or err}") from err


def recording_losses(out_bag: Path | bagio.BagReader, promised: dict[str, int]
                     ) -> dict[str, list[int]]:  # fmt: skip
    """``{topic: [recorded, published]}`` for every topic the stages announced at their end
    (/glamr/stream_end) of which the outputs bag holds fewer messages."""
    from glamr_ros.nodes.stage_node import LAST_INDEX

    try:
        with bagio.opened(out_bag) as r:
            have = {t: i.msgcount for t, i in r.topics.items()}
    except BagError:
        have = {}
    return {
        t: [have.get(t, 0), n]
        for t, n in sorted(promised.items())
        if not t.endswith(LAST_INDEX) and have.get(t, 0) < n
    }


def run(args: argparse.Namespace) -> int:
    """``glamr run``: run the graph (or the batch reference), write the outputs."""
    with contextlib.ExitStack() as stack:  # the outputs bag, opened once for the summary
        return _run(args, stack)


def _run(args: argparse.Namespace, stack: contextlib.ExitStack) -> int:
    from glamr_core.synth.bags import read_result_bag

    cfg = check_params(config.parse_overrides(args.param))  # before anything starts
    # the nodes run in the repository root: every path they get is absolute
    args.bag = Path(args.bag).expanduser().absolute()
    out: Path = Path(args.out).expanduser().absolute()
    args.out = out
    if not 0.0 <= args.max_loss <= 1.0:
        raise GraphError(f"--max-loss must be a share from 0 to 1, got {args.max_loss:g}")
    info = BagInfo(args.bag, float(args.max_gap))
    if not args.quiet or not info.check.clean:
        for line in info.check.lines():
            print(line, file=sys.stderr)
    allow_backwards = any("allow_non_monotonic:=true" in p.lower() for p in args.param)
    problem = info.check.fatal()
    if problem and not (allow_backwards and "backwards" in problem):
        raise GraphError(f"{args.bag}: {problem}")
    _prepare_out(out)
    committed_stamps: list[int] | None = None
    failure: GraphError | None = None
    outputs: Path | bagio.BagReader = out / "outputs"
    if args.batch:
        from glamr_core.synth.bags import write_result_bag

        t0 = time.monotonic()
        frames = run_batch_on_bag(info, cfg)
        timings: dict[str, Any] = {"processing_s": time.monotonic() - t0}
        write_result_bag(frames, out / "outputs")
        method = "batch"
    else:
        with _Signals() as signals:
            try:
                timings = run_graph(info, out, args, signals)
            except KeyboardInterrupt:  # during start-up (run_graph handles it while playing)
                print(f"\nglamr run: interrupted ({signals.name or 'SIGINT'}) during start-up",
                      file=sys.stderr)  # fmt: skip
                timings = {"interrupted": True, "signal": signals.name or "SIGINT"}
            except GraphError as err:  # e.g. a node died: summarise what was committed, then fail
                if not (out / "outputs" / "metadata.yaml").exists():
                    raise
                failure = err
                timings = {"error": str(err).splitlines()[0] if str(err) else repr(err)}
                print(f"glamr run: error: {err}\nglamr run: summarising the committed frames",
                      file=sys.stderr)  # fmt: skip
        if timings.get("interrupted"):  # the graph is down; what follows reads the outputs
            print("glamr run: the graph has stopped; summarising the committed frames (Ctrl-C "
                  "again to skip)", file=sys.stderr, flush=True)  # fmt: skip
        committed_stamps = timings.pop("committed_stamps", None)
        if committed_stamps is not None:  # what glamr run's own subscription got (diagnosis)
            timings["committed_received"] = len(committed_stamps)
        tails = timings.pop("tails", {})
        n_tail = args.interrupt_summary_frames
        if (timings.get("interrupted") and committed_stamps and n_tail > 0
                and len(committed_stamps) > n_tail and tails):  # fmt: skip
            # a long run interrupted: summarised from the frames kept in memory, the outputs
            # bag (finalised) not opened at all
            frames, stage1 = _from_tails(tails)
            window = {"frames": len(frames), "of": len(committed_stamps), "why": (
                f"interrupted: the per-frame figures, top_down.png and the overlay video cover "
                f"the last {len(frames)} of {len(committed_stamps)} committed frames "
                "(glamr run --interrupt-summary-frames 0: all)")}  # fmt: skip
            method = "causal graph" + (" (composed)" if args.composed else "")
            return _report(args, info, out, cfg, frames, timings, method, signals, failure,
                           window, committed_stamps, stage1_record=stage1)
        with contextlib.suppress(BagError):  # else each read below raises the reason
            outputs = stack.enter_context(bagio.BagReader(out / "outputs"))
        try:
            frames = read_result_bag(outputs)
        except BagError as err:
            if failure is not None:
                raise failure from err
            if timings.get("interrupted"):
                print(f"glamr run: interrupted before any output; logs in {out / 'logs'}",
                      file=sys.stderr)  # fmt: skip
                return signals.exit_status
            if "stage_ends" not in timings or HUMANS_TOPIC in (str(err) or ""):
                raise
            frames = []  # the graph ended without committing any frame: reported below
        method = "causal graph" + (" (composed)" if args.composed else "")
        timings["recording_losses"] = recording_losses(outputs, timings.get("stage_ends", {}))
    return _report(args, info, out, cfg, frames, timings, method,
                   signals if not args.batch else None, failure, None, None,
                   stage1_bags=[outputs, info.path])  # fmt: skip


def _report(
    args: argparse.Namespace, info: BagInfo, out: Path, cfg: config.GlamrConfig,
    frames: list[FrameWorldPoses], timings: dict[str, Any], method: str,
    signals: _Signals | None, failure: GraphError | None, window: dict[str, Any] | None,
    committed_stamps: list[int] | None, stage1_bags: Sequence[Any] = (),
    stage1_record: Stage1Record | None = None,
) -> int:  # fmt: skip
    """Write summary.json, top_down.png and the overlay, print the figures; the exit status.
    Stage I's record for the world figures: ``stage1_record`` itself, else the first of
    ``stage1_bags`` that has one."""
    from glamr_core.figures import figures_from_bags, figures_line, world_figures
    from glamr_core.figures import warnings as world_warnings

    summary = summarise(info, frames, timings, method, window, committed_stamps)
    if stage1_record is not None:
        obs, deltas = stage1_record
        summary["world"] = world_figures(frames, obs, deltas or None)
    else:
        summary["world"] = figures_from_bags(frames, stage1_bags)
    # frames whose camera came from TF (the optimizer's /diagnostics count)
    tf = int(timings.get("stages", {}).get("optimizer", {}).get("tf_frames", 0)) > 0
    summary["world"]["warnings"] = world_warnings(summary["world"], tf)
    summary["configuration"] = config.describe_text(cfg)
    write_reports(info, out, frames, summary, not args.no_video)
    print(f"glamr run: {summary['frames_in']} frames in, {summary['frames_out']} committed out, "
          f"{len(summary['missing_frames'])} missing; {out}")  # fmt: skip
    print(figures_line(summary["world"]))
    for text in summary["world"]["warnings"]:
        print(f"glamr run: warning: {text}", file=sys.stderr)
    if "camera_rotation_error_deg" in summary:
        print(f"camera rotation error: median {summary['camera_rotation_error_deg']['median']:.2f}"
              " deg")  # fmt: skip
    for t, (got, n) in timings.get("recording_losses", {}).items():
        print(f"glamr run: warning: the outputs bag holds {got} of the {n} messages published "
              f"on {t}", file=sys.stderr)  # fmt: skip
    if timings.get("interrupted"):
        print("glamr run: interrupted; the outputs above are the frames committed until then",
              file=sys.stderr)  # fmt: skip
        return signals.exit_status if signals is not None else 130
    if failure is not None:
        print(f"glamr run: the run failed ({timings['error']}); the outputs above are the frames "
              f"committed until then; summary in {out / 'summary.json'}", file=sys.stderr)
        return 1
    lost = summary["lost"]
    if lost["share"] > args.max_loss:
        print(f"glamr run: error: {lost['frames']} of {lost['of']} frames lost "
              f"({lost['why']}); more than --max-loss {args.max_loss:g}; summary in "
              f"{out / 'summary.json'}", file=sys.stderr)  # fmt: skip
        return 1
    return 0


def run_batch_on_bag(info: BagInfo, cfg: config.GlamrConfig | None = None
                     ) -> list[FrameWorldPoses]:  # fmt: skip
    """The batch reference over the bag's stage I observations, configured as the graph's
    nodes are (``cfg``: the node defaults with ``--param`` overrides)."""
    from glamr_core.stages import run_batch

    if info.image_topic is not None and OBS_TOPIC not in info.topics:
        raise GraphError(
            "--batch needs stage I observations: run the causal graph first and pass its "
            f"outputs bag (it records {OBS_TOPIC}), or an observation-level bag"
        )
    with bagio.BagReader(info.path) as r:
        obs = [msgconv.msg_to_observations(r.deserialize(m)) for m in r.messages([OBS_TOPIC])]
        if CAMERA_MOTION_TOPIC in r.topics:  # a causal run's measured camera rotations (E_vo)
            deltas = {}
            for m in r.messages([CAMERA_MOTION_TOPIC]):
                msg = r.deserialize(m)
                deltas[msgconv.stamp_ns_of(msg)] = msgconv.msg_to_camera_delta(msg)
            for f in obs:
                f.camera_delta = deltas.get(f.stamp_ns)
    return run_batch(obs, cfg).frames
