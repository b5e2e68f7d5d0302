"""Stage node parameters, derived from the configuration dataclasses (one mechanism).

Every stage node declares three groups of ROS parameters, each from the fields of a frozen
dataclass (name, default, and the field's docstring as the ParameterDescriptor's description;
glamr_core.config.specs):

- :class:`CommonConfig`: the transport settings every stage node shares;
- the node's own ROS-side settings (:data:`NODE_EXTRAS`: output frames, TF, waits);
- the node's section of the algorithm tree :class:`glamr_core.config.GlamrConfig`
  (``tracker_hmr`` -> Stage1Config, ``optimizer`` -> OptimizerStageConfig, ...), nested fields
  as dotted names (``causal.lag``, ``weights.lambda_vo``).

``glamr_ros/config/glamr.yaml`` is generated from the same fields (:func:`params_yaml`,
``python -m glamr_ros.graph.params --write``) as a ROS parameter file; a test checks it is up to
date. ``glamr run --param NODE.NAME:=VALUE`` is checked against the same names
(:func:`check_overrides`) before anything starts.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from glamr_core import config as cfgmod
from glamr_core import odometry
from glamr_core.config import GlamrConfig, ParamSpec
from glamr_core.errors import ConfigError

PARAMS_FILE = Path(__file__).resolve().parents[1] / "config" / "glamr.yaml"
NODES = cfgmod.SECTIONS
"""The stage nodes (each declares ``common`` + its extras + its GlamrConfig section)."""
C = TypeVar("C")


@dataclass(frozen=True)
class CommonConfig:
    """Transport settings every stage node shares."""

    mode: Literal["offline", "live"] = "offline"
    """offline (reliable QoS, lockstep acks, nothing dropped) or live (sensor-data QoS, bounded
    queue, drops counted)."""
    lockstep: bool = True
    """offline: ack every input frame on /glamr/lockstep/ack once it is taken in, so the bag
    player never outruns the graph."""
    queue_size: int = 5
    """live: input frames kept waiting for the stage; when full the oldest is dropped and
    counted on /diagnostics."""
    qos_depth: int = 100
    """offline: history depth of the reliable subscriptions and publishers (>= the player's
    lockstep window)."""
    diagnostics_period: float = 1.0
    """Seconds between /diagnostics messages (rate, latency, queue depth, drops, rejected
    inputs)."""
    end_idle_timeout: float = 3.0
    """After the end of the input stream was announced: flush once nothing arrived for this many
    seconds, even if frames are missing."""
    exit_on_end: bool = True
    """offline: exit (status 0) once the stream has ended and the stage is flushed."""
    upstream_gone_s: float = 20.0
    """offline: seconds without input, once every publisher the input topics had is gone,
    after which the stage ends its stream although no end was announced (an upstream that died
    without saying so; also when no frame ever came). glamr run --respawn raises it, so that a
    restarted upstream has time to come back."""
    run_dir: str = ""
    """Folder for the node's start marker; a node that finds its marker there is a restart and
    rejoins the lockstep run (empty: off)."""
    torch_threads: int = 1
    """torch intra-op threads of this process."""
    max_gap_s: float = 2.0
    """A step between two frames' header stamps larger than this (s) is a discontinuity of the
    stream: the first stage cuts tracks and per-person streams there, /diagnostics counts it."""

    def __post_init__(self) -> None:
        if self.mode not in ("offline", "live"):
            raise ConfigError(f"parameter mode must be 'offline' or 'live', got {self.mode!r}")
        if self.queue_size < 1 or self.qos_depth < 1:
            raise ConfigError("queue_size and qos_depth must be >= 1")
        if self.diagnostics_period <= 0:
            raise ConfigError("diagnostics_period must be > 0 s")
        if self.torch_threads < 1:
            raise ConfigError("torch_threads must be >= 1")
        if self.max_gap_s <= 0:
            raise ConfigError("max_gap_s must be > 0 s")

    @property
    def offline(self) -> bool:
        return self.mode == "offline"


@dataclass(frozen=True)
class TrackerNodeConfig:
    """tracker_hmr's ROS-side settings."""

    use_camera_info: bool = True
    """Take the intrinsics from /camera/camera_info when it has arrived (else the default
    f = sqrt(W^2 + H^2), centred)."""
    camera_info_wait: float = 10.0
    """offline: seconds the first image waits for /camera/camera_info when that topic has a
    publisher and none has arrived yet (CameraInfo is a side input: without the wait, whether
    the first frame got the bag's intrinsics or the default depended on message timing, and
    that one frame moved the whole run's world frame)."""
    measure_camera_rotation: bool = True
    """Measure the camera rotation between consecutive images from the background (corners
    tracked outside the people's boxes, rotation-only RANSAC; glamr_core.perception.camera_motion)
    and publish it on /glamr/camera_motion for stage IV's E_vo term."""


@dataclass(frozen=True)
class OptimizerNodeConfig:
    """optimizer's ROS-side settings (outputs)."""

    camera_motion_wait: float = 10.0
    """offline: seconds to wait for a frame's /glamr/camera_motion message when that topic has a
    publisher (it is published before the frame's observations, so it is normally there)."""
    world_frame: str = "world"
    """Frame id of the world (z up) in the outputs and TF."""
    camera_frame: str = "camera"
    """TF child frame of the camera (T_world_camera)."""
    path_length: int = 1000
    """Most recent poses kept in /glamr/camera_path (0: all, grows without bound)."""
    publish_tf: bool = True
    """Publish /tf: world -> camera and world -> body_<id>."""
    publish_markers: bool = True
    """Publish /glamr/markers (skeleton MarkerArray)."""
    publish_rep155: bool = True
    """Publish /humans/bodies/tracked, /humans/bodies/<id>/roi and /skeleton2d (REP-155)."""
    person_topic_retire_s: float = 10.0
    """A person's /humans/bodies/<id>/ publishers (roi, skeleton2d, joint_states, each holding a
    transient-local history) are destroyed once the person has been absent from the outputs for
    this many seconds of image time (and 2 s of wall time since their last message); they come
    back if the id does. Without it a long run keeps every person ever seen (0: never)."""
    use_tf: bool = True
    """Use the robot's /tf and /tf_static as camera evidence (AbsolutePose, E_abs): when they
    connect ``fixed_frame`` to the images' frame_id at the first frame, every output is in
    ``fixed_frame`` and the camera's own TF is not republished (REP-105); otherwise the outputs
    are in ``world_frame`` as without TF."""
    fixed_frame: str = "odom"
    """The robot's fixed frame (REP-105: odom, or map with localisation; z up, the floor at
    z = 0) that TF connects to the camera."""
    tf_sigma_translation: float = odometry.TF_SIGMA_TRANSLATION_M
    """Trust in the TF camera position: standard deviation per axis, metres."""
    tf_sigma_roll_pitch_deg: float = odometry.TF_SIGMA_ROLL_PITCH_DEG
    """Trust in the TF camera tilt (an IMU-backed roll / pitch): standard deviation, degrees."""
    tf_sigma_yaw_deg: float = odometry.TF_SIGMA_YAW_DEG
    """Trust in the TF camera heading (odometry yaw drifts): standard deviation, degrees."""
    body_tf_parent: Literal["world", "sensor"] = "world"
    """Parent of the body_<id> TF frames: 'world' (the output frame: fixed_frame with TF, else
    world_frame) or 'sensor' (the images' frame, as REP-155 asks)."""
    tf_wait: float = 2.0
    """Seconds stage IV waits for TF covering a frame's stamp when another node publishes /tf
    (offline; live waits at most 0.1 s)."""

    def __post_init__(self) -> None:
        for name in ("tf_sigma_translation", "tf_sigma_roll_pitch_deg", "tf_sigma_yaw_deg"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"optimizer.{name} must be > 0, got {getattr(self, name)}")
        if self.body_tf_parent not in ("world", "sensor"):
            raise ConfigError(f"optimizer.body_tf_parent must be world or sensor, got "
                              f"{self.body_tf_parent!r}")  # fmt: skip
        if self.tf_wait < 0:
            raise ConfigError(f"optimizer.tf_wait must be >= 0, got {self.tf_wait}")
        if not self.person_topic_retire_s >= 0:
            raise ConfigError("optimizer.person_topic_retire_s must be >= 0, got "
                              f"{self.person_topic_retire_s}")  # fmt: skip


@dataclass(frozen=True)
class _NoExtras:
    """No ROS-side settings beyond the common ones."""


NODE_EXTRAS: dict[str, type] = {
    "tracker_hmr": TrackerNodeConfig,
    "infiller": _NoExtras,
    "traj_pred": _NoExtras,
    "optimizer": OptimizerNodeConfig,
}
"""Each stage node's ROS-side settings dataclass."""


@dataclass(frozen=True)
class NodeParams:
    """What a stage node's parameters decode into."""

    common: CommonConfig
    extras: Any
    """The node's :data:`NODE_EXTRAS` dataclass instance."""
    section: Any
    """The node's GlamrConfig section (Stage1Config, InfillerStageConfig, ...)."""


def section_class(node: str) -> type:
    """The GlamrConfig section dataclass of a stage node."""
    if node not in NODES:
        raise ConfigError(f"unknown stage node {node!r} (have {', '.join(NODES)})")
    return type(getattr(GlamrConfig(), node))


def node_specs(node: str) -> list[tuple[str, list[ParamSpec]]]:
    """``[(group, specs)]`` of a stage node: common, the node's extras, its section."""
    return [
        ("common", cfgmod.specs(CommonConfig)),
        (node, cfgmod.specs(NODE_EXTRAS[node])),
        (f"{node} (GlamrConfig.{node})", cfgmod.specs(section_class(node))),
    ]


def _check_unique(node: str) -> None:
    seen: set[str] = set()
    for _, group in node_specs(node):
        for s in group:
            if s.name in seen:
                raise ConfigError(f"parameter {node}.{s.name} is declared twice")
            seen.add(s.name)


def _declared(node: Any, group: list[ParamSpec]) -> dict[str, Any]:
    """Declare each spec of ``group`` on ``node`` (default, description; any type may be
    given: from_flat checks it, naming the parameter) and return ``{name: value}``."""
    from rcl_interfaces.msg import ParameterDescriptor

    vals: dict[str, Any] = {}
    for s in group:
        node.declare_parameter(
            s.name, s.default,
            ParameterDescriptor(description=s.description, dynamic_typing=True),
        )  # fmt: skip
        vals[s.name] = node.get_parameter(s.name).value
    return vals


def declare_config(node: Any, cls: type[C], where: str) -> C:
    """Declare every field of dataclass ``cls`` on ``node`` as a ROS parameter and decode the
    values into a ``cls`` (the bag player's and the recorder's parameters; the same mechanism
    as the stage nodes'). A list of strings may hold '' entries (a ROS list cannot be empty
    and typed at once): they are dropped."""
    specs = cfgmod.specs(cls)
    vals = _declared(node, specs)
    for s in specs:
        v = vals[s.name]
        if v is None and s.default == []:  # an empty list in a parameter file
            vals[s.name] = []
        elif isinstance(v, list) and all(isinstance(x, str) for x in v):
            vals[s.name] = [x for x in v if x]
    return cfgmod.from_flat(cls, vals, where)


def declare(node: Any, section: str) -> NodeParams:
    """Declare every parameter of stage node ``section`` on ``node`` and decode the values
    (ConfigError naming the parameter if one was given a wrong value)."""
    _check_unique(section)
    values = [_declared(node, group) for _, group in node_specs(section)]
    return NodeParams(
        common=cfgmod.from_flat(CommonConfig, values[0], f"{section}"),
        extras=cfgmod.from_flat(NODE_EXTRAS[section], values[1], f"{section}"),
        section=cfgmod.from_flat(section_class(section), values[2], f"{section}"),
    )


def ros_only_names() -> dict[str, set[str]]:
    """Per stage node, the parameter names that are not part of GlamrConfig (common + extras)."""
    common = {s.name for s in cfgmod.specs(CommonConfig)}
    return {n: common | {s.name for s in cfgmod.specs(NODE_EXTRAS[n])} for n in NODES}


def check_overrides(overrides: dict[str, dict[str, Any]], other_nodes: dict[str, type]
                    ) -> GlamrConfig:  # fmt: skip
    """Check ``{node: {name: value}}`` (from ``--param``) against every node's declared
    parameters, decoding each value (ConfigError naming close matches for a typo); returns
    the GlamrConfig they give. ``other_nodes``: non-stage nodes (player, recorder) and their
    parameter dataclasses."""
    ros_only = ros_only_names()
    stage = {n: v for n, v in overrides.items() if n in NODES or n not in other_nodes}
    for n, vals in stage.items():
        if n not in NODES:
            continue
        for name, value in vals.items():
            if name in ros_only[n]:
                cls = CommonConfig if name in {s.name for s in cfgmod.specs(CommonConfig)} \
                    else NODE_EXTRAS[n]  # fmt: skip
                cfgmod.replace_path(cls(), name, value, f"{n}.{name}")
    for n, vals in overrides.items():
        if n in other_nodes:
            for name, value in vals.items():
                cfgmod.check_field(other_nodes[n], name, value, f"{n}.{name}")
    ignore = {**ros_only, **{k: set() for k in other_nodes}}
    return cfgmod.apply_overrides(GlamrConfig(), stage, ignore=ignore)


def total_lag_frames(config: GlamrConfig, traj_lag: int) -> int:
    """Frames between an input frame and its committed output through stages II-IV."""
    c = config.optimizer.causal
    return config.infiller.lag + traj_lag + c.lag + c.stride - 1


# --------------------------------------------------------------------------------------------
# the generated parameter file


def _yaml_value(v: Any) -> str:
    text: str = yaml.safe_dump(v, default_flow_style=True, width=1000).strip()
    return text.removesuffix("...").strip()


def params_yaml() -> str:
    """glamr_ros/config/glamr.yaml: every stage node's parameters, then the bag player's and
    the recorder's, with their defaults and descriptions, as a ROS 2 parameter file (nested
    maps = dotted names)."""
    lines = [
        "# GENERATED from the configuration dataclasses (glamr_core/config.py: GlamrConfig;",
        "# glamr_ros/graph/params.py: CommonConfig and each node's own settings;",
        "# glamr_ros/tools/bag_player.py: PlayerConfig; glamr_ros/tools/recorder.py:",
        "# RecorderConfig) by",
        "#   python -m glamr_ros.graph.params --write",
        "# Do not edit: change a field there instead (tests/ros/test_params.py checks this file).",
        "# Use it (or an edited copy) as `--ros-args --params-file FILE`, or override one value",
        "# with `glamr run BAG --param NODE.NAME:=VALUE`. Numbers set to -1 and empty strings",
        "# mean 'none' where the description says so.",
        "",
    ]
    from glamr_ros.tools.bag_player import PlayerConfig
    from glamr_ros.tools.recorder import RecorderConfig

    tools = {"bag_player": PlayerConfig, "recorder": RecorderConfig}
    groups = {n: node_specs(n) for n in NODES}
    groups |= {n: [(n, cfgmod.specs(cls))] for n, cls in tools.items()}
    for node, node_groups in groups.items():
        lines += [f"{node}:", "  ros__parameters:"]
        for group, group_specs in node_groups:
            if not group_specs:
                continue
            lines.append(f"    # --- {group}")
            opened: list[str] = []
            for s in group_specs:
                parts = s.name.split(".")
                k = 0
                while k < min(len(opened), len(parts) - 1) and opened[k] == parts[k]:
                    k += 1
                opened = opened[:k]
                for p in parts[k:-1]:
                    lines.append("    " + "  " * len(opened) + f"{p}:")
                    opened.append(p)
                ind = "    " + "  " * len(opened)
                for ln in textwrap.wrap(s.description, 96 - len(ind)) or [""]:
                    lines.append(f"{ind}# {ln}".rstrip())
                lines.append(f"{ind}{parts[-1]}: {_yaml_value(s.default)}")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m glamr_ros.graph.params",
        description="Print (or --write) glamr_ros/config/glamr.yaml, the stage nodes' "
        "parameters generated from the configuration dataclasses.",
    )
    p.add_argument("--write", action="store_true", help=f"write {PARAMS_FILE}")
    a = p.parse_args(argv)
    text = params_yaml()
    if a.write:
        PARAMS_FILE.write_text(text)
        print(f"wrote {PARAMS_FILE}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
