"""The one writer of benchmark reports: ``docs/results/<name>.md`` and ``<name>.json``.

Every report starts with the same header, so that a figure can be traced to what produced it:
the command, the date (UTC), the git commit (and whether the tree had uncommitted changes),
the machine (CPU model, cores and the vector extensions that decide the speed of the numeric
kernels), the load average when the report was written (other jobs share the machine), the
versions of Python, numpy and torch, and the configuration the benchmark ran (a dict). Then
the benchmark's own body (tables, notes) in the Markdown and its own fields in the JSON:

- ``<prefix>.json``: ``{"header": {...}, **data}`` (the benchmark's fields at the top level,
  as before, beside the header);
- ``<prefix>.md``: ``# title``, the header as a few lines, then the body.

Use::

    from glamr_core.bench.report import write_report
    write_report(args.out / "bench_stream", "Streaming cost ...", body_markdown, result,
                 command=command, config=vars(args))
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import json
import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from glamr_core.errors import ConfigError
from glamr_core.paths import repo_root

#: The CPU flags worth naming (x86 and Arm): the kernels numpy, torch and XNNPACK pick.
ISA_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx_vnni", "amx_int8",
             "asimd", "sve")  # fmt: skip
#: Packages whose versions every header names (others can be added per report).
PACKAGES = ("numpy", "torch")


def results_dir() -> Path:
    """``<repo>/docs/results``, where the reports live."""
    return repo_root() / "docs" / "results"


def out_prefix(path: Path) -> Path:
    """``x.json`` / ``x.md`` / ``x`` -> ``x`` (what a ``--out`` option may be given as)."""
    return path.with_suffix("") if path.suffix in (".json", ".md") else path


def cpu_facts() -> dict[str, Any]:
    """{"cpu": model name, "cores": logical CPUs, "isa": the :data:`ISA_FLAGS` it has,
    "arch": platform.machine()}, from /proc/cpuinfo where there is one."""
    name = ""
    flags: set[str] = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("model name", "Model name") and not name:
                name = value.strip()
            elif key in ("flags", "Features") and not flags:
                flags = set(value.split())
    except OSError:
        pass
    name = name or platform.processor() or platform.machine()
    isa = [f for f in ISA_FLAGS if f in flags]
    return {"cpu": name, "cores": os.cpu_count(), "isa": isa, "arch": platform.machine()}


def software_versions(extra: Sequence[str] = ()) -> dict[str, str]:
    """Versions of Python and of :data:`PACKAGES` (+ ``extra``); "not installed" where absent.
    Read from the package metadata, so nothing is imported."""
    out = {"python": platform.python_version()}
    for name in (*PACKAGES, *extra):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def git_state(root: Path | None = None) -> dict[str, Any]:
    """{"commit": HEAD's sha or None, "dirty": uncommitted changes to tracked files or None}."""
    cwd = root or repo_root()
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()  # fmt: skip
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                                cwd=cwd, capture_output=True, text=True, timeout=10,
                                check=True).stdout  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": sha, "dirty": bool(status.strip())}


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command this process runs as, ``glamr ...`` when started through the glamr CLI."""
    args = list(sys.argv if argv is None else argv)
    cli = os.path.join("glamr_ros", "tools", "cli.py")
    if args and (Path(args[0]).name == "glamr" or args[0].endswith(cli)):
        args[0] = "glamr"
    return shlex.join(args)


def config_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a configuration: a dataclass, an argparse Namespace or a mapping
    (paths become strings, nested dataclasses dicts, callables are left out)."""
    if config is None:
        return {}
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        items: Mapping[str, Any] = dataclasses.asdict(config)
    elif isinstance(config, argparse.Namespace):
        items = vars(config)
    elif isinstance(config, Mapping):
        items = config
    else:
        raise ConfigError(
            f"config must be a dataclass, an argparse.Namespace or a mapping, got "
            f"{type(config).__name__}"
        )
    return {str(k): _plain(v) for k, v in items.items() if not callable(v)}


def _plain(v: Any) -> Any:
    if isinstance(v, Path):
        return str(v)
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return _plain(dataclasses.asdict(v))
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple | set | frozenset):
        return [_plain(x) for x in v]
    if hasattr(v, "tolist"):  # numpy scalars and arrays
        return v.tolist()
    return v


def header(
    command: str | None = None, config: Any = None, software: Sequence[str] = ()
) -> dict[str, Any]:
    """The common header (see the module docstring) of a report written now.

    Args:
        command: the command to show (a benchmark may write it shorter or more reproducible
            than its argv); default :func:`command_line`.
        config: the configuration the benchmark ran (see :func:`config_dict`).
        software: package names beyond :data:`PACKAGES` whose versions matter here.
    """
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "command": command or command_line(),
        "argv": list(sys.argv),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S"),
        **git_state(),
        "machine": cpu_facts(),
        "load_average_1_5_15": [round(x, 2) for x in load],
        "software": software_versions(software),
        "config": config_dict(config),
    }


def header_markdown(h: Mapping[str, Any]) -> str:
    """The header as Markdown lines (each but the last ends in two spaces: a line break)."""
    m = h["machine"]
    isa = ", ".join(m["isa"]) or "no AVX2 / NEON flags"
    commit = h.get("commit")
    if commit:
        rev = f"commit {commit[:12]}" + (" + uncommitted changes" if h.get("dirty") else "")
    else:
        rev = "commit unknown"
    load = " / ".join(f"{x:.2f}" for x in h["load_average_1_5_15"])
    soft = ", ".join(f"{k} {v}" for k, v in h["software"].items())
    cfg = h.get("config") or {}
    lines = [
        f"Command: `{h['command']}`",
        f"Run: {h['date_utc']} UTC, {rev}.",
        f"Machine: {m['cpu']} ({m['cores']} logical CPUs; {isa}); load average (1 / 5 / 15 "
        f"min) when written {load}.",
        f"Software: {soft}.",
    ]
    if cfg:
        lines.append(
            "Configuration: " + ", ".join(f"`{k}={json.dumps(v)}`" for k, v in cfg.items()) + "."
        )
    return "  \n".join(lines)


def write_report(
    prefix: Path,
    title: str,
    body: str,
    data: Mapping[str, Any],
    *,
    command: str | None = None,
    config: Any = None,
    software: Sequence[str] = (),
) -> tuple[Path, Path]:
    """Write ``<prefix>.md`` and ``<prefix>.json`` with the common header (folders created).

    Args:
        prefix: e.g. ``results_dir() / "bench_stream"`` (a ``.md`` / ``.json`` suffix is
            dropped).
        title: the Markdown page's title (without ``#``).
        body: the benchmark's own Markdown (tables, notes), after the header.
        data: the benchmark's own JSON fields (must not use the key ``"header"``).
        command, config, software: see :func:`header`.

    Returns:
        (the .md path, the .json path).
    """
    if "header" in data:
        raise ConfigError("a report's data must not use the key 'header' (the writer's own)")
    h = header(command, config, software)
    prefix = out_prefix(Path(prefix))
    prefix.parent.mkdir(parents=True, exist_ok=True)
    md = prefix.parent / (prefix.name + ".md")
    js = prefix.parent / (prefix.name + ".json")
    js.write_text(json.dumps({"header": h, **_plain(dict(data))}, indent=1, default=str) + "\n")
    md.write_text(f"# {title}\n\n{header_markdown(h)}\n\n{body.strip()}\n")
    return md, js
