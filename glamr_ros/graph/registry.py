"""Node classes by name, so launch files and the test harness can say ``node: bag_player``.

A launch file names a node class either by a registered short name (a key of
:data:`NODE_CLASSES`) or directly as ``"package.module:ClassName"``. Modules are imported only
when a node is started, so the registry costs nothing.

Contract for a node class (what the launcher's composed and process modes both rely on):
- it subclasses ``rclpy.node.Node`` and its ``__init__`` takes keyword arguments only and forwards
  them to ``Node.__init__`` (``def __init__(self, **kwargs): super().__init__("name", **kwargs)``);
  the launcher passes ``cli_args`` (node name, namespace and topic remappings as
  ``--ros-args -r ...``) and ``parameter_overrides``;
- it declares its parameters in ``__init__``;
- a node that can finish by itself has an ``exit_code`` attribute: None while it runs, set to
  its exit status when done (0 finished, anything else failure); it may also raise
  ``SystemExit(code)`` from a callback (only a single-threaded executor passes that on; rclpy's
  MultiThreadedExecutor loses it, so set ``exit_code`` first). Any other exception escaping a
  callback is a failure.
- its module's console entry point is ``main = glamr_ros.graph.node_runner.node_main(TheClass)``.

To add a node, add one line to :data:`NODE_CLASSES`.
"""

from __future__ import annotations

import importlib

from glamr_core.errors import ConfigError

# short name -> "module:Class"
NODE_CLASSES: dict[str, str] = {
    "bag_player": "glamr_ros.tools.bag_player:BagPlayer",
    "recorder": "glamr_ros.tools.recorder:Recorder",
    "tracker_hmr": "glamr_ros.nodes.tracker_hmr:TrackerHmrNode",
    "infiller": "glamr_ros.nodes.infiller:InfillerNode",
    "traj_pred": "glamr_ros.nodes.traj_pred:TrajPredNode",
    "optimizer": "glamr_ros.nodes.optimizer:OptimizerNode",
    "talker": "glamr_ros.nodes.demo:Talker",
    "listener": "glamr_ros.nodes.demo:Listener",
}


def resolve_target(name: str) -> str:
    """``"module:Attr"`` for a registered short name or an explicit ``"module:Attr"``."""
    if name in NODE_CLASSES:
        return NODE_CLASSES[name]
    if ":" in name:
        return name
    known = ", ".join(sorted(NODE_CLASSES))
    raise ConfigError(
        f"unknown node class {name!r}: use a registered name ({known}) or 'package.module:Class'"
    )


def import_target(target: str) -> object:
    """Import ``"module:Attr"`` and return the attribute.

    Raises:
        ConfigError: the module or the attribute does not exist.
    """
    module_name, _, attr = resolve_target(target).partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError(f"cannot import {module_name!r} for {target!r}: {err}") from err
    try:
        return getattr(module, attr)
    except AttributeError as err:
        raise ConfigError(f"module {module_name!r} has no {attr!r} (from {target!r})") from err
