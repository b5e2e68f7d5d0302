"""glamr_ros.graph.params: the YAML defaults map into the core configs without drifting from
them."""

from __future__ import annotations

from dataclasses import fields

import pytest

from glamr_core.errors import ConfigError
from glamr_core.perception.stage1 import Stage1Config
from glamr_ros.graph.params import defaults, stage1_config


def test_tracker_hmr_defaults_are_the_core_defaults() -> None:
    """Every tracker_hmr parameter that names a Stage1Config field has the core default, so
    the node and ``glamr_core`` runs (benchmarks, tests) behave alike out of the box."""
    v = defaults("tracker_hmr")
    core = Stage1Config()
    names = {f.name for f in fields(Stage1Config)} & set(v)
    assert {"edge_tiles_every", "edge_tile_budget_ms", "coarse_every", "max_people"} <= names
    for name in names - {"model_dir", "keypoint_format"}:
        assert v[name] == getattr(core, name), name
    assert stage1_config(v) == core


def test_tracker_hmr_rejects_a_bad_tile_setting() -> None:
    v = dict(defaults("tracker_hmr"), edge_tile_budget_ms=-5.0)
    with pytest.raises(ConfigError):
        stage1_config(v)
    off = stage1_config(dict(defaults("tracker_hmr"), edge_tiles_every=0))
    assert off.edge_tiles_every == 0


def test_tracker_hmr_landmark_model_choice() -> None:
    v = defaults("tracker_hmr")
    assert stage1_config(v).landmark_model == "int8mid"
    assert stage1_config(dict(v, landmark_model="float")).landmark_model == "float"
    with pytest.raises(ConfigError, match="landmark_model"):
        stage1_config(dict(v, landmark_model="int4"))
