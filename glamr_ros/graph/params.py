"""Stage node parameters: declared from glamr_ros/config/glamr.yaml, mapped into core configs.

The YAML holds, per section (``common`` for every stage node, then one per node), each
parameter's default and description. :func:`declare` declares ``common`` + a node's section on
a node (with the description as the ParameterDescriptor) and returns the values;
the ``*_config`` functions here are the only place where ROS parameter values become the core
configuration dataclasses.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from glamr_core.errors import ConfigError
from glamr_core.optimizer.config import CausalConfig, EnergyWeights
from glamr_core.stages import (
    InfillerStageConfig,
    OptimizerStageConfig,
    TrajectoryStageConfig,
)
from glamr_core.types import KeypointFormat

PARAMS_FILE = Path(__file__).resolve().parents[1] / "config" / "glamr.yaml"
SECTIONS = ("common", "tracker_hmr", "infiller", "traj_pred", "optimizer")


@functools.cache
def schema() -> dict[str, dict[str, tuple[Any, str]]]:
    """``section -> name -> (default, description)`` from :data:`PARAMS_FILE`."""
    raw = yaml.safe_load(PARAMS_FILE.read_text())
    out: dict[str, dict[str, tuple[Any, str]]] = {}
    for section in SECTIONS:
        if section not in raw:
            raise ConfigError(f"{PARAMS_FILE} lacks section {section!r}")
        out[section] = {k: (v["default"], str(v["description"])) for k, v in raw[section].items()}
    return out


def defaults(section: str) -> dict[str, Any]:
    """Defaults of ``common`` + ``section``."""
    s = schema()
    vals = {k: d for k, (d, _) in s["common"].items()}
    vals.update({k: d for k, (d, _) in s[section].items()})
    return vals


def declare(node: Any, section: str) -> dict[str, Any]:
    """Declare ``common`` + ``section`` on ``node``; return the (possibly overridden) values."""
    from rcl_interfaces.msg import ParameterDescriptor

    s = schema()
    if section not in s:
        raise ConfigError(f"unknown parameter section {section!r} (have {list(s)})")
    values: dict[str, Any] = {}
    for sec in ("common", section):
        for name, (default, desc) in s[sec].items():
            node.declare_parameter(name, default, ParameterDescriptor(description=desc))
            values[name] = node.get_parameter(name).value
    return values


@dataclass(frozen=True)
class CommonConfig:
    """Transport settings every stage node shares (see the ``common`` section)."""

    mode: str
    """offline or live."""
    lockstep: bool
    """Ack input frames (offline)."""
    queue_size: int
    """Live input queue length."""
    qos_depth: int
    """Offline reliable history depth."""
    diagnostics_period: float
    """Seconds between /diagnostics messages."""
    end_idle_timeout: float
    """Seconds of silence after the announced end before flushing anyway."""
    exit_on_end: bool
    """Exit once flushed (offline)."""
    run_dir: str
    """Start-marker folder (restart detection); empty = off."""
    torch_threads: int
    """torch threads of the process."""

    @property
    def offline(self) -> bool:
        return self.mode == "offline"


def common_config(v: dict[str, Any]) -> CommonConfig:
    """The ``common`` values as a checked :class:`CommonConfig`."""
    if v["mode"] not in ("offline", "live"):
        raise ConfigError(f"parameter mode must be 'offline' or 'live', got {v['mode']!r}")
    if int(v["queue_size"]) < 1 or int(v["qos_depth"]) < 1:
        raise ConfigError("queue_size and qos_depth must be >= 1")
    if float(v["diagnostics_period"]) <= 0:
        raise ConfigError("diagnostics_period must be > 0 s")
    return CommonConfig(
        mode=str(v["mode"]),
        lockstep=bool(v["lockstep"]),
        queue_size=int(v["queue_size"]),
        qos_depth=int(v["qos_depth"]),
        diagnostics_period=float(v["diagnostics_period"]),
        end_idle_timeout=float(v["end_idle_timeout"]),
        exit_on_end=bool(v["exit_on_end"]),
        run_dir=str(v["run_dir"]),
        torch_threads=int(v["torch_threads"]),
    )


def _seed(v: Any) -> int | None:
    return None if int(v) < 0 else int(v)


def infiller_config(v: dict[str, Any]) -> InfillerStageConfig:
    """``infiller`` values -> :class:`InfillerStageConfig`."""
    return InfillerStageConfig(
        method=v["method"], weights=str(v["weights"]), lag=int(v["lag"]), seed=_seed(v["seed"])
    )


def trajectory_config(v: dict[str, Any]) -> TrajectoryStageConfig:
    """``traj_pred`` values -> :class:`TrajectoryStageConfig`."""
    return TrajectoryStageConfig(
        method=v["method"], weights=str(v["weights"]), seed=_seed(v["seed"]),
        resample=bool(v["resample"]),
    )  # fmt: skip


def optimizer_config(v: dict[str, Any]) -> OptimizerStageConfig:
    """``optimizer`` values -> :class:`OptimizerStageConfig` (causal window + energy weights)."""
    base = CausalConfig()  # fields not exposed as parameters keep the core defaults
    solver = replace(base.solver, method=v["solver"], max_iters=int(v["max_iters"]))
    causal = replace(
        base, lag=int(v["lag"]), stride=int(v["stride"]), window=int(v["window"]),
        anchor_weight=float(v["anchor_weight"]), solver=solver,
    )  # fmt: skip
    weights = replace(
        EnergyWeights(),
        lambda_2d=float(v["lambda_2d"]), lambda_traj=float(v["lambda_traj"]),
        lambda_reg=float(v["lambda_reg"]), lambda_cam=float(v["lambda_cam"]),
        lambda_pen=float(v["lambda_pen"]), lambda_vo=float(v["lambda_vo"]),
        vo_hold_weight=float(v["vo_hold_weight"]), camera_motion=v["camera_motion"],
    )  # fmt: skip
    return OptimizerStageConfig(causal=causal, weights=weights)


def keypoint_format(v: dict[str, Any]) -> KeypointFormat:
    """``tracker_hmr.keypoint_format`` -> KeypointFormat."""
    name = str(v["keypoint_format"]).lower()
    table = {"coco17": KeypointFormat.COCO17, "openpose18": KeypointFormat.OPENPOSE18}
    if name not in table:
        raise ConfigError(f"keypoint_format must be coco17 or openpose18, got {name!r}")
    return table[name]


def stage1_config(v: dict[str, Any]) -> Any:
    """``tracker_hmr`` values -> glamr_core.perception.stage1.Stage1Config."""
    from glamr_core.perception.stage1 import Stage1Config

    return Stage1Config(
        coarse_every=int(v["coarse_every"]), max_people=int(v["max_people"]),
        edge_tiles_every=int(v["edge_tiles_every"]),
        edge_tile_budget_ms=float(v["edge_tile_budget_ms"]),
        min_pose_score=float(v["min_pose_score"]), keypoint_format=keypoint_format(v),
        landmark_model=str(v["landmark_model"]),
        model_dir=Path(v["model_dir"]) if v["model_dir"] else None,
    )  # fmt: skip


def total_lag_frames(v_inf: dict[str, Any], v_opt: dict[str, Any], traj_lag: int) -> int:
    """Frames between an input frame and its committed output through stages II-IV."""
    return int(v_inf["lag"]) + traj_lag + int(v_opt["lag"]) + int(v_opt["stride"]) - 1
