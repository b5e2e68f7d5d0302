"""glamr_ros.graph.params: the stage nodes' parameters are derived from the one configuration
tree (glamr_core.config.GlamrConfig), the parameter file is generated from it, and --param
overrides are checked against it."""

from __future__ import annotations

import dataclasses

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from glamr_core import config as cfgmod
from glamr_core.config import GlamrConfig
from glamr_core.errors import ConfigError
from glamr_ros.graph import params


def _declared(node_name: str, overrides: dict[str, object] | None = None) -> params.NodeParams:
    """Declare a stage node's parameters on a real rclpy node (own context) and decode them."""
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        po = [Parameter(k, value=v) for k, v in (overrides or {}).items()]
        node = Node(f"param_probe_{node_name}", context=ctx, parameter_overrides=po)
        try:
            return params.declare(node, node_name)
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("node", params.NODES)
def test_a_node_declares_exactly_its_config_section_with_the_core_defaults(node: str) -> None:
    """Field for field: what a stage node decodes from its declared defaults is the core
    default section, so the graph and every in-process run (benchmarks, --batch) agree."""
    got = _declared(node)
    assert got.section == getattr(GlamrConfig(), node)
    assert got.common == params.CommonConfig()
    assert got.extras == params.NODE_EXTRAS[node]()


def test_a_nested_override_reaches_the_core_config_and_a_bad_one_is_named() -> None:
    got = _declared("optimizer", {"causal.lag": 4, "weights.lambda_vo": 0, "world_frame": "odom"})
    assert got.section.causal.lag == 4
    assert got.section.weights.lambda_vo == 0.0  # an int accepted for a float
    assert got.extras.world_frame == "odom"
    with pytest.raises(ConfigError, match=r"optimizer\.causal\.lag"):
        _declared("optimizer", {"causal.lag": "ten"})
    with pytest.raises(ConfigError, match="window"):  # the dataclass's own validation
        _declared("optimizer", {"causal.window": 3})


def test_the_parameter_file_is_generated_from_the_dataclasses() -> None:
    """glamr_ros/config/glamr.yaml is what `python -m glamr_ros.graph.params --write` makes."""
    assert params.PARAMS_FILE.read_text() == params.params_yaml(), (
        "glamr_ros/config/glamr.yaml is stale: run python -m glamr_ros.graph.params --write"
    )


def test_the_parameter_file_loads_as_ros_parameters_equal_to_the_defaults() -> None:
    import yaml

    data = yaml.safe_load(params.PARAMS_FILE.read_text())

    def flat(d: dict[str, object], pre: str = "") -> dict[str, object]:
        out: dict[str, object] = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{pre}{k}."))
            else:
                out[pre + k] = v
        return out

    for node in params.NODES:
        vals = flat(data[node]["ros__parameters"])
        want = {**cfgmod.flatten(params.CommonConfig()),
                **cfgmod.flatten(params.NODE_EXTRAS[node]()),
                **cfgmod.flatten(getattr(GlamrConfig(), node))}  # fmt: skip
        assert vals == want, node


def test_every_parameter_has_a_description() -> None:
    for node in params.NODES:
        for _, group in params.node_specs(node):
            for s in group:
                assert s.description and not s.description.startswith("("), f"{node}.{s.name}"


def test_overrides_are_checked_before_a_run() -> None:
    from glamr_ros.tools.bag_player import PlayerConfig
    from glamr_ros.tools.recorder import RecorderConfig

    other = {"bag_player": PlayerConfig, "recorder": RecorderConfig}
    ok = params.check_overrides(
        cfgmod.parse_overrides(["optimizer.causal.lag:=5", "infiller.method:=linear",
                                "optimizer.world_frame:=odom", "bag_player.rate:=2.0",
                                "tracker_hmr.mode:=live"]), other)  # fmt: skip
    assert ok.optimizer.causal.lag == 5 and ok.infiller.method == "linear"
    # YAML 1.1 reads 1e-5 as text: a float parameter still takes it
    tol = params.check_overrides(cfgmod.parse_overrides(
        ["optimizer.causal.solver.rel_tol:=1e-5", "optimizer.weights.lambda_2d:=2E3"]), other)
    assert tol.optimizer.causal.solver.rel_tol == 1e-5 and tol.optimizer.weights.lambda_2d == 2000.0
    assert dataclasses.replace(ok, optimizer=GlamrConfig().optimizer,
                               infiller=GlamrConfig().infiller) == GlamrConfig()  # fmt: skip
    bad = {
        "optimzer.causal.lag:=5": "did you mean optimizer",
        "optimizer.weights.lamda_vo:=0": "did you mean weights.lambda_vo",
        "optimizer.causal.lag:=five": "optimizer.causal.lag",
        "optimizer.causal.solver.rel_tol:=1e-3x": "not a valid float",
        "optimizer.causal.solver.rel_tol:=nan": "a finite number",
        "infiller.method:=cvea": "choose auto",
        "infiller.lag:=": "empty value",
        "bag_player.rat:=2": "did you mean rate",
        "optimizer.causal:=3": "group of parameters",
        "infiller.lag": "NODE.NAME:=VALUE",
    }
    for item, msg in bad.items():
        with pytest.raises(ConfigError, match=msg):
            params.check_overrides(cfgmod.parse_overrides([item]), other)


def test_the_configuration_and_the_player_load_neither_opencv_nor_torch() -> None:
    """glamr_core.config reads stage I's settings from glamr_core.perception.config (no cv2,
    no stage I) and stage IV's from glamr_core.optimizer.config (the package exports lazily, so
    no torch); the bag player and the recorder decode their parameters through the same tree
    (glamr_ros.graph.params.declare_config) without loading torch: start-up cost of the nodes
    that never run a network."""
    import subprocess
    import sys

    code = ("import sys, glamr_core.config; bad = {'cv2', 'torch', 'glamr_core.perception.stage1'}"
            " & set(sys.modules); assert not bad, bad; import glamr_core.fielddoc as f; "
            "from glamr_ros.tools.bag_player import PlayerConfig; "
            "assert f.field_docs(PlayerConfig)['rate']")  # fmt: skip
    subprocess.run([sys.executable, "-c", code], check=True)
    player = (
        "import sys; from glamr_ros.tools import bag_player, recorder; "
        "assert 'torch' not in sys.modules, 'torch loaded'; "
        "from glamr_core.optimizer import solve_batch; assert 'torch' in sys.modules"
    )
    subprocess.run([sys.executable, "-c", player], check=True)
