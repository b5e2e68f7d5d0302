"""The one configuration tree of GLAMR-ROS, and the one way to override it.

:class:`GlamrConfig` holds every algorithm setting of the four stages, one section per stage
node (``tracker_hmr``, ``infiller``, ``traj_pred``, ``optimizer``). Every section is a frozen
dataclass with a docstring per field, validated in ``__post_init__``; each default lives in
exactly one place, the field. Everything else is derived from it:

- the ROS parameters of the stage nodes (glamr_ros.graph.params declares :func:`flatten`'s
  dotted names, with the field docstrings as descriptions) and the generated parameter file
  ``glamr_ros/config/glamr.yaml`` (checked against the tree by a test);
- ``glamr run``, ``glamr run --batch`` and every benchmark, which start from ``GlamrConfig()``
  (the node defaults) and apply ``--param NODE.PATH:=VALUE`` overrides with
  :func:`apply_overrides`.

Parameter encoding (ROS parameters have no "None" and no nested values): a nested dataclass
becomes dotted names (``optimizer.causal.lag``); ``X | None`` is encoded as ``-1`` for numbers
and ``""`` for strings and paths; an Enum by its lower-case name; a tuple as a list.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import functools
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar, Union

import yaml

from glamr_core.errors import ConfigError
from glamr_core.fielddoc import field_docs
from glamr_core.optimizer.config import (
    BatchInit,
    CausalConfig,
    EnergyWeights,
    SolverConfig,
    batch_solver_config,
)
from glamr_core.perception.config import Stage1Config

C = TypeVar("C")

InfillerMethod = Literal["auto", "cvae", "linear", "last_pose"]
"""Stage II methods (glamr_core.stages.make_infiller)."""
TrajectoryMethod = Literal["auto", "cvae", "static", "camera_frame"]
"""Stage III methods (glamr_core.stages.TrajectoryStage)."""


def _choices(lit: Any) -> tuple[str, ...]:
    return tuple(typing.get_args(lit))


@dataclass(frozen=True)
class InfillerStageConfig:
    """Stage II (motion infilling)."""

    method: InfillerMethod = "auto"
    """'cvae' (trained CVAE Transformer), 'linear' (linear interpolation baseline),
    'last_pose' (hold baseline), or 'auto': 'cvae' if ``weights`` exists, else 'linear'."""
    weights: str = ""
    """Infiller checkpoint; empty = glamr_core/weights/infiller.pt."""
    lag: int = 10
    """Fixed lag L in frames: frame t is committed once frame t + L has been seen."""
    seed: int | None = None
    """None = decode from the prior mean (deterministic); an int = seeded samples."""
    pose_smoothing_s: float = 1.0 / 30.0
    """Std (seconds) of a Gaussian smoothing of stage I's body pose over each person's observed
    frames, within the lag (glamr_core.infiller.smooth_observed_poses; 0 = stage I's pose as
    it is). Stage I fits every image on its own, so its pose jitters frame to frame; one frame
    at 30 fps weighs the frames beside it 0.61 and 0.14; below 12 fps (the demo bag's 10) the
    neighbours are beyond its reach (2.5 std) and nothing changes.
    Measured (session 22; docs/results/world_frame_session22.md): on the synthetic suites'
    stage I noise PA-MPJPE of visible frames 47.9 -> 37.2 mm (v2), 48.7 -> 37.6 (held-out kinds),
    46.3 -> 36.0 (v1); its cost on clean corpus motion (test split) 2.6 mm mean, 6.7 p90; 2 and
    3 frames cost 7.9 / 12 mm there and were worse on the suites' G-MPJPE."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pose_smoothing_s) and self.pose_smoothing_s >= 0):
            raise ConfigError(
                f"infiller pose_smoothing_s must be >= 0 seconds, got {self.pose_smoothing_s}")
        if self.method not in _choices(InfillerMethod):
            raise ConfigError(
                f"infiller method must be one of {', '.join(_choices(InfillerMethod))}, "
                f"got {self.method!r}"
            )
        if self.lag < 0:
            raise ConfigError(f"infiller lag must be >= 0 frames, got {self.lag}")


@dataclass(frozen=True)
class TrajectoryStageConfig:
    """Stage III (global trajectory prediction)."""

    method: TrajectoryMethod = "auto"
    """'cvae' (trained CVAE LSTM: the causal net streaming, the bidirectional one in batch),
    'static' (the no-predictor baseline: every person stands upright where they are, the
    optimiser moves them), 'camera_frame' (the "without trajectory predictor" ablation: stage
    I's camera-frame root under a static, level camera), or 'auto': 'cvae' if ``weights``
    exists, else 'static'."""
    weights: str = ""
    """Causal trajectory checkpoint (streaming); empty = glamr_core/weights/traj_causal.pt."""
    batch_weights: str = ""
    """Trajectory checkpoint of the batch reference (non-causal: whole tracks at once); empty =
    glamr_core/weights/trajectory.pt (the paper's bidirectional net) if it exists, else the
    causal net of ``weights``."""
    seed: int | None = None
    """None = the prior mean (deterministic); an int = a seeded sample."""
    resample: bool = True
    """Upsample slower input to the network's 30 fps by an integer factor (glamr_core.stages)."""

    def __post_init__(self) -> None:
        if self.method not in _choices(TrajectoryMethod):
            raise ConfigError(
                f"trajectory method must be one of {', '.join(_choices(TrajectoryMethod))}, "
                f"got {self.method!r}"
            )


@dataclass(frozen=True)
class OptimizerStageConfig:
    """Stage IV (global optimisation)."""

    causal: CausalConfig = field(default_factory=CausalConfig)
    """Window W, stride S, lag L, anchors, solver of the streaming smoother."""
    weights: EnergyWeights = field(default_factory=EnergyWeights)
    """Energy weights (paper defaults)."""
    confidence_decay: float = 0.95
    """Per-frame factor of an infilled person's confidence since their last observation."""
    keypoint_weights: bool = True
    """Scale each 2D keypoint's confidence by the reliability weight of its SMPL-derived point
    (glamr_core.keypoints.keypoint_weights: points approximated from joints count less)."""
    camera_dof: Literal["auto", "free", "rotation_only"] = "auto"
    """'auto' = a 6-DoF camera whose centre holds still at the frames where stage I's image
    measurement says it did not move (CameraDelta.centre 'still': rotation-only vs general
    two-view model selection on the background, glamr_core.perception.camera_motion); 'free' =
    the paper's 6-DoF camera, the image verdict ignored; 'rotation_only' = the camera centre
    holds still at every frame (a tripod, a pan-tilt head, a robot standing), whatever the
    image says. A held frame gets a CentreHold camera evidence item
    (glamr_core.optimizer.evidence; its weight EnergyWeights.cam_w_fixed_centre)."""
    batch_solver: SolverConfig = field(default_factory=batch_solver_config)
    """Solver of the batch reference (glamr_core.stages.run_batch; why 200 iterations:
    glamr_core.optimizer.config.batch_solver_config)."""
    covariance_scale: float = 0.126
    """Calibration factor of the published root-position covariance (HumanPose
    position_covariance = this x the residual variance x the root block of stage IV's inverse
    normal matrix, glamr_core.optimizer.uncertainty, + ``covariance_floor_m``^2 I, + the
    hidden growth ``covariance_hidden_growth_mps``); fitted with the floor on pan_1p, orbit_1p,
    walk_2p of the synthetic suite v2 with TF by ``glamr bench-uncertainty``
    (docs/results/uncertainty_calibration.md; refitted in session 13 for the causal windows'
    E_2D offset / size terms: 0.141 / 0.17 m before)."""
    covariance_floor_m: float = 0.18
    """Standard deviation (m) added in quadrature on each axis of the published root-position
    covariance (+ this^2 I): the error the normal equations cannot see (monocular depth, stage
    III's bias, conditioning on frozen frames); fitted with ``covariance_scale``."""
    covariance_hidden_growth_mps: float = 0.2
    """Growth (m/s) of the published root-position standard deviation on each horizontal axis
    (world x, y) while a person is not seen: + (this x time_since_seen)^2 on the x and y
    diagonal of a hidden person-frame (a person extrapolated at a velocity known to about this
    much). Without it (before session 19) the causal ellipses of people hidden for over 2 s
    held 4-18 % of their errors within 2 sigma (suite v2 with TF, held-out sequences): the
    causal windows condition on their frozen frames, so their normal equations do not see how
    far a hidden person drifted. 0.2 is the growth of ``glamr bench-uncertainty``'s
    scale + floor + growth fit on the fit sequences; the scale and the floor were kept, so the
    term only adds variance to hidden frames and no ellipse got smaller
    (docs/results/uncertainty_calibration.md). 0 = off."""
    confidence_fit: tuple[float, float] = (0.25, 0.5)
    """An observed person-frame's published confidence is stage I's times a factor falling
    linearly from 1 to 0 as its committed body's distance from its own 2D keypoints (median
    keypoint, glamr_core.figures.off_evidence_share) grows from the first to the second share
    of its box height; a hidden person-frame's carries the factor of their last observed one.
    A planner then sees which placements the image contradicts (on a zoomed vtest bag, tracks
    seen once at the image border, their depth misjudged, sat 230-740 px off their keypoints
    with stage I's confidence 0.86-0.99). The demo bag's bodies: 0.09 median, 0.18 p90, 1.9 %
    over 0.25."""
    batch_init: BatchInit = "auto"
    """Where the batch reference's LM starts (glamr_core.optimizer.config.BatchInit): 'paper'
    (the paper's initialisation), 'causal' (the fixed-lag smoother's result), 'best' (LM
    from both, the lower final energy kept; docs/optimizer.md) or 'auto' ('causal' where the
    camera has a pose from TF, else 'best': with TF, 'best' picked a hidden person's heading
    winding by a margin of 1e-4 of the energy; suite v2 with TF 644.2 -> 461.3 mm)."""

    def __post_init__(self) -> None:
        if self.batch_init not in _choices(BatchInit):
            raise ConfigError(f"batch_init must be one of {', '.join(_choices(BatchInit))}, "
                              f"got {self.batch_init!r}")  # fmt: skip
        if self.camera_dof not in ("auto", "free", "rotation_only"):
            raise ConfigError(
                f"camera_dof must be 'auto', 'free' or 'rotation_only', got {self.camera_dof!r}"
            )
        lo, hi = self.confidence_fit
        if not 0.0 <= lo < hi:
            raise ConfigError(f"confidence_fit must be two shares 0 <= lo < hi, got {lo}, {hi}")
        if not self.covariance_floor_m >= 0.0:
            raise ConfigError(f"covariance_floor_m must be >= 0, got {self.covariance_floor_m}")
        if not self.covariance_hidden_growth_mps >= 0.0:
            raise ConfigError("covariance_hidden_growth_mps must be >= 0, got "
                              f"{self.covariance_hidden_growth_mps}")
        if not self.covariance_scale > 0.0:
            raise ConfigError(f"covariance_scale must be > 0, got {self.covariance_scale}")
        if not 0.0 <= self.confidence_decay <= 1.0:
            raise ConfigError(f"confidence_decay must be in [0, 1], got {self.confidence_decay}")


@dataclass(frozen=True)
class GlamrConfig:
    """Every algorithm setting of the four stages: one section per stage node."""

    tracker_hmr: Stage1Config = field(default_factory=Stage1Config)
    """Stage I: detection, tracking, camera-frame human mesh recovery."""
    infiller: InfillerStageConfig = field(default_factory=InfillerStageConfig)
    """Stage II: motion infilling."""
    traj_pred: TrajectoryStageConfig = field(default_factory=TrajectoryStageConfig)
    """Stage III: global trajectory prediction."""
    optimizer: OptimizerStageConfig = field(default_factory=OptimizerStageConfig)
    """Stage IV: the global optimiser (streaming smoother and batch reference)."""


SECTIONS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(GlamrConfig))
"""The stage nodes' names, which are also the sections of :class:`GlamrConfig`."""


# --------------------------------------------------------------------------------------------
# dataclass <-> flat parameters


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


@dataclass(frozen=True)
class ParamSpec:
    """One leaf of a configuration tree as a flat (ROS) parameter."""

    name: str
    """Dotted path below the section, e.g. ``causal.solver.max_iters``."""
    annotation: Any
    """The field's type."""
    default: Any
    """The default, encoded as a parameter value (:func:`encode`)."""
    description: str
    """The field's docstring (and the encoding of None, where there is one)."""


def _optional(tp: Any) -> Any | None:
    """``X`` for ``X | None`` (else None)."""
    if typing.get_origin(tp) in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0]
    return None


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def specs(cls: type, prefix: str = "", default_obj: Any = None) -> list[ParamSpec]:
    """Every leaf field of dataclass ``cls`` (recursively), in declaration order; defaults
    from ``default_obj`` (else ``cls()``), so a nested section's default is its parent's."""
    out: list[ParamSpec] = []
    docs = field_docs(cls)
    default_obj = cls() if default_obj is None else default_obj
    for f in dataclasses.fields(cls):
        tp = _hints(cls)[f.name]
        name = prefix + f.name
        value = getattr(default_obj, f.name)
        if _is_dataclass_type(tp):
            out.extend(specs(tp, name + ".", value))
            continue
        desc = docs.get(f.name, "")
        inner = _optional(tp)
        if inner is not None:
            desc += ' (-1: none)' if inner in (int, float) else ' (empty: none)'
        out.append(ParamSpec(name, tp, encode(tp, value), desc.strip()))
    return out


def encode(tp: Any, value: Any) -> Any:
    """A field value as a ROS parameter value (module docstring)."""
    inner = _optional(tp)
    if inner is not None:
        if value is None:
            return -1 if inner is int else (-1.0 if inner is float else "")
        return encode(inner, value)
    if isinstance(value, enum.Enum):
        return value.name.lower()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple):
        return [encode(type(v), v) for v in value]
    if isinstance(value, float):
        return float(value)
    return value


def _fail(where: str, tp: Any, value: Any, why: str = "") -> ConfigError:
    name = getattr(tp, "__name__", str(tp))
    return ConfigError(f"{where}: {value!r} is not a valid {name}{': ' + why if why else ''}")


def decode(tp: Any, value: Any, where: str) -> Any:
    """A parameter value back into a field value of type ``tp`` (ConfigError if it is not one)."""
    inner = _optional(tp)
    if inner is not None:
        if (inner in (int, float) and isinstance(value, int | float) and not isinstance(
                value, bool) and value < 0) or (value == "" and inner in (str, Path)):  # fmt: skip
            return None
        if value is None:
            return None
        return decode(inner, value, where)
    origin = typing.get_origin(tp)
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            raise _fail(where, tp, value, "choose " + " | ".join(map(str, choices)))
        return value
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise _fail(where, tp, value, "a list")
        args = typing.get_args(tp)
        elem = args[0]
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(decode(elem, v, where) for v in value)
        if len(value) != len(args):
            raise _fail(where, tp, value, f"{len(args)} entries")
        return tuple(decode(a, v, where) for a, v in zip(args, value, strict=True))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        names = {m.name.lower(): m for m in tp}
        key = str(value).lower()
        if key not in names:
            raise _fail(where, tp, value, "choose " + " | ".join(names))
        return names[key]
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(where, tp, value, "true or false")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _fail(where, tp, value)
        return value
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads 1e-5 (an exponent without a dot) as text
            try:
                value = float(value)
            except ValueError:
                raise _fail(where, tp, value) from None
            if not math.isfinite(value):
                raise _fail(where, tp, value, "a finite number")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _fail(where, tp, value)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise _fail(where, tp, value, "a string")
        return value
    if tp is Path:
        if not isinstance(value, str | Path):
            raise _fail(where, tp, value, "a path")
        return Path(value)
    raise ConfigError(f"{where}: fields of type {tp} cannot be set as parameters")


def flatten(cfg: Any) -> dict[str, Any]:
    """``{dotted name: parameter value}`` of a configuration dataclass instance."""
    out: dict[str, Any] = {}
    for s in specs(type(cfg)):
        obj = cfg
        for part in s.name.split("."):
            obj = getattr(obj, part)
        out[s.name] = encode(s.annotation, obj)
    return out


def _suggest(name: str, known: list[str]) -> str:
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.6)
    return f" (did you mean {', '.join(close)}?)" if close else ""


def replace_path(cfg: C, name: str, value: Any, where: str = "") -> C:
    """``cfg`` with the leaf at dotted ``name`` set to parameter ``value`` (decoded and
    validated; ConfigError naming close matches for an unknown name)."""
    parts = name.split(".")
    cls: type = type(cfg)
    fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    where = where or name
    if parts[0] not in fields:
        known = [s.name for s in specs(cls)]
        raise ConfigError(f"unknown parameter {where!r}{_suggest(name, known)}")
    tp = _hints(cls)[parts[0]]
    if _is_dataclass_type(tp):
        if len(parts) == 1:
            raise ConfigError(f"{where!r} is a group of parameters; set one of its fields")
        new: Any = replace_path(getattr(cfg, parts[0]), ".".join(parts[1:]), value, where)
    else:
        if len(parts) > 1:
            raise ConfigError(f"unknown parameter {where!r}: {parts[0]} has no fields")
        new = decode(tp, value, where)
    try:
        return dataclasses.replace(cfg, **{parts[0]: new})  # type: ignore[type-var]
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{where}: {err}") from None


def check_field(cls: type, name: str, value: Any, where: str) -> Any:
    """Decode ``value`` for the (non-nested) field ``name`` of dataclass ``cls`` without an
    instance (for classes with required fields); ConfigError for an unknown name or a bad
    value."""
    hints = _hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    if name not in names:
        raise ConfigError(f"unknown parameter {where!r}{_suggest(name, names)}")
    return decode(hints[name], value, where)


def from_flat(cls: type[C], values: dict[str, Any], where: str = "") -> C:
    """A ``cls`` from defaults overridden by ``{dotted name: parameter value}``."""
    cfg: C = cls()
    for name, value in values.items():
        cfg = replace_path(cfg, name, value, f"{where}.{name}" if where else name)
    return cfg


# --------------------------------------------------------------------------------------------
# overrides: NODE.PATH:=VALUE


def parse_value(text: str, where: str) -> Any:
    """A command-line value, read as YAML as ``ros2 param`` does (``5``, ``0.5``, ``true``,
    ``[1, 2]``, ``linear``); an empty value is an error (quote it: ``''``)."""
    if text.strip() == "":
        raise ConfigError(f"{where}: empty value (write '' for an empty string)")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: cannot read value {text!r}: {err}") from None


def parse_override(item: str) -> tuple[str, str, Any]:
    """``NODE.PATH:=VALUE`` -> (node, path, value)."""
    key, sep, text = item.partition(":=")
    node, dot, path = key.strip().partition(".")
    if not sep or not dot or not path:
        raise ConfigError(f"--param {item!r} is not NODE.NAME:=VALUE (e.g. infiller.lag:=5)")
    return node, path, parse_value(text, f"--param {item!r}")


def parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """Several ``NODE.PATH:=VALUE`` -> ``{node: {path: value}}`` (later items win)."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        node, path, value = parse_override(item)
        out.setdefault(node, {})[path] = value
    return out


def apply_overrides(cfg: GlamrConfig, overrides: dict[str, dict[str, Any]] | list[str],
                    ignore: dict[str, set[str]] | None = None) -> GlamrConfig:  # fmt: skip
    """``cfg`` with ``{node: {path: value}}`` (or ``NODE.PATH:=VALUE`` strings) applied.

    ``ignore``: per node, names that are valid but not part of the tree (a ROS node's own
    transport / output parameters, checked elsewhere). Unknown nodes and names raise
    ConfigError with the closest known names."""
    if isinstance(overrides, list):
        overrides = parse_overrides(overrides)
    ignore = ignore or {}
    for node, values in overrides.items():
        if node not in SECTIONS:
            if node in ignore:
                continue
            known = list(dict.fromkeys([*SECTIONS, *ignore]))  # each node named once
            raise ConfigError(
                f"--param: unknown node {node!r}{_suggest(node, known)}; "
                f"nodes with parameters: {', '.join(known)}"
            )
        skip = ignore.get(node, set())
        section = getattr(cfg, node)
        for path, value in values.items():
            if path in skip:
                continue
            try:
                section = replace_path(section, path, value, f"{node}.{path}")
            except ConfigError as err:
                if "unknown parameter" in str(err) and skip:
                    known = [s.name for s in specs(type(section))] + sorted(skip)
                    raise ConfigError(
                        f"unknown parameter '{node}.{path}'{_suggest(path, known)}"
                    ) from None
                raise
        cfg = dataclasses.replace(cfg, **{node: section})
    return cfg


def describe(cfg: GlamrConfig, only_changed: bool = False) -> dict[str, dict[str, Any]]:
    """``{section: {name: value}}`` of a configuration (for reports: what a benchmark ran);
    ``only_changed``: just the values that differ from the defaults."""
    out: dict[str, dict[str, Any]] = {}
    base = GlamrConfig()
    for sec in SECTIONS:
        vals = flatten(getattr(cfg, sec))
        if only_changed:
            ref = flatten(getattr(base, sec))
            vals = {k: v for k, v in vals.items() if ref.get(k) != v}
        out[sec] = vals
    return out


def describe_text(cfg: GlamrConfig) -> str:
    """One line: the configuration as overrides of the node defaults (``defaults`` if none)."""
    ch = describe(cfg, only_changed=True)
    items = [f"{s}.{k}:={v}" for s, d in ch.items() for k, v in d.items()]
    return "node defaults" + (" with " + " ".join(items) if items else "")
