"""glamr_core.bench.report: the one writer of docs/results/<name>.md / .json."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from glamr_core.bench import report as R
from glamr_core.errors import ConfigError


@dataclass(frozen=True)
class _Inner:
    lag: int = 10


@dataclass(frozen=True)
class _Config:
    method: str = "cvae"
    weights: Path = Path("/w/infiller.pt")
    inner: _Inner = field(default_factory=_Inner)


def test_writes_md_and_json_with_the_common_header(tmp_path: Path) -> None:
    data = {"rows": [{"method": "a", "mm": np.float64(1.5)}], "frames": np.int64(3)}
    md, js = R.write_report(
        tmp_path / "sub" / "bench_x.json",  # a suffix is dropped, folders are made
        "Benchmark X",
        "| a | b |\n|---|---|\n| 1 | 2 |\n",
        data,
        command="glamr bench-x --frames 3",
        config=_Config(),
    )
    assert (md, js) == (tmp_path / "sub" / "bench_x.md", tmp_path / "sub" / "bench_x.json")
    doc = json.loads(js.read_text())
    assert doc["rows"] == [{"method": "a", "mm": 1.5}] and doc["frames"] == 3
    h = doc["header"]
    assert h["command"] == "glamr bench-x --frames 3"
    assert set(h) >= {"date_utc", "commit", "dirty", "machine", "load_average_1_5_15", "software"}
    assert h["machine"]["cores"] >= 1 and isinstance(h["machine"]["isa"], list)
    assert set(h["software"]) >= {"python", "numpy", "torch"}
    assert h["config"] == {"method": "cvae", "weights": "/w/infiller.pt", "inner": {"lag": 10}}
    text = md.read_text()
    assert text.startswith("# Benchmark X\n\nCommand: `glamr bench-x --frames 3`")
    for part in ("Run: ", "Machine: ", "Software: python", "numpy", '`method="cvae"`'):
        assert part in text
    assert text.endswith("| 1 | 2 |\n")


def test_config_forms() -> None:
    ns = argparse.Namespace(frames=3, out=Path("/o"), fn=print)
    assert R.config_dict(ns) == {"frames": 3, "out": "/o"}  # callables left out
    assert R.config_dict({"a": (1, 2)}) == {"a": [1, 2]}
    assert R.config_dict(None) == {}
    with pytest.raises(ConfigError):
        R.config_dict(42)


def test_header_key_is_the_writers_own(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        R.write_report(tmp_path / "x", "X", "", {"header": 1})


def test_command_line_names_the_glamr_cli() -> None:
    assert R.command_line(["/venv/bin/glamr", "bench-stream", "--frames", "3"]) == (
        "glamr bench-stream --frames 3"
    )
    assert R.command_line(["python", "-c", "a b"]) == "python -c 'a b'"


def test_out_prefix() -> None:
    assert R.out_prefix(Path("a/b.json")) == Path("a/b")
    assert R.out_prefix(Path("a/b.md")) == Path("a/b")
    assert R.out_prefix(Path("a/b")) == Path("a/b")
