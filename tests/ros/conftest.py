"""Fixtures for ROS graph tests: each graph in its own ROS domain (glamr_ros.graph.session)."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from glamr_ros.graph.session import RosGraph

ROOT = Path(__file__).resolve().parents[2]

GraphFactory = Callable[..., RosGraph]


@pytest.fixture
def ros_graph(tmp_path: Path) -> Iterator[GraphFactory]:
    """``ros_graph(description, arguments=None, start=True) -> RosGraph``.

    ``description`` is a launch dict (docs/launch.md schema) or a launch YAML path. The graph
    runs from the repository root (so ``tests.ros.graph_nodes:...`` classes import), logs under
    ``tmp_path/graph-N``, and is stopped at teardown; its output is echoed to stderr (pytest
    shows it for failing tests).
    """
    graphs: list[RosGraph] = []

    def make(
        description: Mapping[str, Any] | Path,
        arguments: Mapping[str, str] | None = None,
        start: bool = True,
    ) -> RosGraph:
        log_dir = tmp_path / f"graph-{len(graphs)}"
        kwargs: dict[str, Any] = {"echo": sys.stderr, "cwd": ROOT}
        if isinstance(description, Path):
            graph = RosGraph.from_file(description, log_dir, arguments, **kwargs)
        else:
            graph = RosGraph.from_dict(description, log_dir, arguments, **kwargs)
        graphs.append(graph)
        return graph.start() if start else graph

    yield make
    for graph in graphs:
        graph.stop()
