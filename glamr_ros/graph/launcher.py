"""``glamr launch FILE.yaml [name:=value ...]``: start a described set of nodes, supervise them.

There is no ``ros2 launch`` with the ROS wheels, so this is the project's launcher. The YAML
schema is documented in docs/launch.md; in short::

    version: 1
    arguments: {bag: {default: bags/demo, description: input bag}}
    mode: processes            # or composed: all class nodes in one process, one executor
    nodes:
      - name: player
        node: bag_player       # a registered node class (glamr_ros.graph.registry) or module:Class
        parameters: {bag: $(arg bag), lockstep: true}
        remappings: {/camera/image_raw: /cam/image}
        on_exit: shutdown      # when it finishes (exit 0) stop the others too
      - name: rec
        entry: glamr_ros.tools.recorder:main   # or module: some.module, or command: [exe, ...]

A second Ctrl-C while stopping skips the rest of the current wait (SIGTERM / SIGKILL at once).

Supervision: each process runs in its own session with its output piped; every line is
forwarded as ``[name] line`` and saved to ``<log_dir>/<name>.log``. A node that exits non-zero
(and has no respawn left) is a failure: the launcher stops all others and exits 1. Stopping
(Ctrl-C, SIGTERM, a failure, or an ``on_exit: shutdown`` node finishing) sends SIGINT to every
process group, then SIGTERM after ``shutdown_timeout`` s, then SIGKILL after ``kill_timeout`` s;
``stop_last`` nodes (recorders) get the same once the others have exited. The exit status
is 0 only if no node failed and every node stopped on SIGINT. Every child gets
this process's pid in ``GLAMR_PARENT_PID``; node_runner children then ask the kernel for SIGTERM
when it dies (:func:`glamr_ros.graph.sigsafe.die_with_parent`), so no node outlives a launcher
that was killed without stopping them. Spawn from the main thread only (the kernel signals when
the spawning thread ends).

The same :class:`Launch` class runs the graphs of the test harness (:mod:`glamr_ros.graph.session`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import FrameType
from typing import Any, Literal, TextIO

import yaml

from glamr_core.errors import ConfigError
from glamr_core.paths import repo_root
from glamr_ros.graph.registry import resolve_target
from glamr_ros.graph.rosenv import (
    PYTHON,
    DomainLease,
    RosEnv,
    fixed_domain,
    lease_domain,
    ros_log_root,
)
from glamr_ros.graph.sigsafe import DUMP_SIGNAL, LOG_FILE_ENV, PARENT_PID_ENV

NodeKind = Literal["node", "entry", "module", "command"]
OnExit = Literal["continue", "shutdown"]
Executor = Literal["multi_threaded", "single_threaded"]
_KINDS: tuple[NodeKind, ...] = ("node", "entry", "module", "command")
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
_SUBST_RE = re.compile(r"\$\((arg|env|dirname|repo)(?:\s+([^)]*))?\)")
#: Exit statuses that count as a clean stop after the launcher sent SIGINT / SIGTERM.
_CLEAN_STOP = {0, 130, -signal.SIGINT, 143, -signal.SIGTERM}


@dataclass(frozen=True)
class NodeSpec:
    """One node (or command) of a launch description.

    Attributes:
        name: node name (``__node:=``), unique in the launch; also the log prefix.
        kind: how it starts: ``node`` (a Node class, see glamr_ros.graph.registry), ``entry`` (a
            ``module:function`` console entry point), ``module`` (``python -m``), ``command``.
        target: the class / ``module:function`` / module name; for ``command`` the executable.
        namespace: ROS namespace (``__ns:=``); empty = root.
        parameters: ROS parameters, flat ``{name: value}`` (nested YAML maps become dotted names).
        parameter_files: ROS parameter YAML files (``--params-file``); ``parameters`` win.
        remappings: ``(from, to)`` topic/service remappings.
        args: extra command-line arguments before ``--ros-args`` (not for ``node`` kind).
        env: extra environment variables of this process.
        respawn: restart the process when it exits non-zero (a finished node is not restarted).
        respawn_delay: seconds to wait before a restart.
        max_respawns: restarts allowed before a failure stops the launch.
        on_exit: ``shutdown``: when this node finishes (exit 0) stop the whole launch (exit 0);
            ``continue``: keep the others running.
        container: nodes of ``node`` kind with the same container name run composed in one
            process (one executor); None = a process of its own.
        stop_last: when the launch stops, this node's process gets its SIGINT only after every
            other process has exited (a recorder: it keeps what the others publish while they
            stop). Ignored for a container that also holds nodes without it.
    """

    name: str
    kind: NodeKind
    target: str
    namespace: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)
    parameter_files: tuple[Path, ...] = ()
    remappings: tuple[tuple[str, str], ...] = ()
    args: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)
    respawn: bool = False
    respawn_delay: float = 1.0
    max_respawns: int = 5
    on_exit: OnExit = "continue"
    container: str | None = None
    stop_last: bool = False


@dataclass(frozen=True)
class LaunchSpec:
    """A whole launch description (see docs/launch.md).

    Attributes:
        nodes: the nodes, in start order.
        executor: executor of composed containers (a node alone in its process always gets
            a SingleThreadedExecutor, like its own ``main``).
        shutdown_timeout: seconds between SIGINT and SIGTERM when stopping.
        kill_timeout: seconds between SIGTERM and SIGKILL.
        source: the file it came from (None when built in code).
        domain: the ROS domain when ``glamr launch`` gets no ``--domain`` (auto | inherit | N).
    """

    nodes: tuple[NodeSpec, ...]
    executor: Executor = "multi_threaded"
    shutdown_timeout: float = 10.0
    kill_timeout: float = 5.0
    source: Path | None = None
    domain: str = "auto"

    def composed(self, container: str = "container") -> LaunchSpec:
        """This launch with every ``node``-kind node put into one container process."""
        return replace(
            self,
            nodes=tuple(
                replace(n, container=n.container or container) if n.kind == "node" else n
                for n in self.nodes
            ),
        )


# ---------------------------------------------------------------------------------------------
# Parsing


def _flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, name + "."))
        else:
            out[name] = value
    return out


class _Substituter:
    def __init__(self, arguments: Mapping[str, str], dirname: Path) -> None:
        self.arguments = arguments
        self.dirname = dirname

    def _one(self, match: re.Match[str]) -> str:
        kind, operand = match.group(1), (match.group(2) or "").strip()
        if kind == "arg":
            if operand not in self.arguments:
                raise ConfigError(
                    f"$(arg {operand}) is not declared under 'arguments:' of the launch file"
                )
            return self.arguments[operand]
        if kind == "env":
            if operand not in os.environ:
                raise ConfigError(f"$(env {operand}): environment variable {operand} is not set")
            return os.environ[operand]
        if kind == "dirname":
            return str(self.dirname)
        return str(repo_root())

    def __call__(self, value: Any) -> Any:
        if isinstance(value, str):
            whole = _SUBST_RE.fullmatch(value.strip())
            text = _SUBST_RE.sub(self._one, value)
            # A scalar that is exactly one substitution takes the YAML type of the result, so
            # `rate: $(arg rate)` with rate:=0.5 gives a float parameter.
            return yaml.safe_load(text) if whole and text.strip() else text
        if isinstance(value, list):
            return [self(v) for v in value]
        if isinstance(value, dict):
            return {k: self(v) for k, v in value.items()}
        return value


def _require(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ConfigError(f"{where}: {msg}")


_NODE_KEYS = {
    "name", "node", "entry", "module", "command", "namespace", "parameters", "parameter_files",
    "remappings", "args", "env", "respawn", "respawn_delay", "max_respawns", "on_exit",
    "container", "stop_last",
}  # fmt: skip
_TOP_KEYS = {
    "version", "arguments", "mode", "executor", "shutdown_timeout", "kill_timeout",
    "parameters", "nodes", "domain",
}  # fmt: skip


def _parse_node(
    raw: Any, index: int, subst: _Substituter, common: dict[str, Any], base: Path
) -> NodeSpec:
    where = f"nodes[{index}]"
    _require(isinstance(raw, dict), where, "each node must be a mapping")
    unknown = set(raw) - _NODE_KEYS
    _require(not unknown, where, f"unknown keys {sorted(unknown)} (allowed: {sorted(_NODE_KEYS)})")
    raw = subst(raw)
    name = raw.get("name")
    _require(
        isinstance(name, str) and bool(_NAME_RE.match(name)), where, "'name' must be a ROS name"
    )
    where = f"node {name!r}"
    kinds = [k for k in _KINDS if k in raw]
    _require(len(kinds) == 1, where, f"give exactly one of {', '.join(_KINDS)} (got {kinds})")
    kind = kinds[0]
    target_raw = raw[kind]
    args: list[str] = [str(a) for a in raw.get("args", [])]
    if kind == "command":
        _require(
            isinstance(target_raw, list) and len(target_raw) > 0,
            where,
            "'command' must be a non-empty list [executable, arg, ...]",
        )
        target = str(target_raw[0])
        args = [str(a) for a in target_raw[1:]] + args
    else:
        _require(
            isinstance(target_raw, str) and bool(target_raw), where, f"'{kind}' must be a string"
        )
        target = resolve_target(target_raw) if kind == "node" else target_raw
        if kind == "entry":
            _require(":" in target, where, "'entry' must be 'package.module:function'")
        if kind == "node":
            _require(not args, where, "'args' is not allowed for a node class; use parameters")
    params = raw.get("parameters", {}) or {}
    _require(isinstance(params, dict), where, "'parameters' must be a mapping")
    remaps = raw.get("remappings", {}) or {}
    _require(isinstance(remaps, dict), where, "'remappings' must be a mapping from: to")
    env = raw.get("env", {}) or {}
    _require(isinstance(env, dict), where, "'env' must be a mapping")
    on_exit = raw.get("on_exit", "continue")
    _require(on_exit in ("continue", "shutdown"), where, "'on_exit' must be continue or shutdown")
    container = raw.get("container")
    _require(
        container is None or (kind == "node" and isinstance(container, str)),
        where,
        "'container' is only for node classes and must be a string",
    )
    respawn = bool(raw.get("respawn", False))
    _require(not (respawn and container), where, "composed nodes cannot respawn")
    stop_last = raw.get("stop_last", False)
    _require(isinstance(stop_last, bool), where, "'stop_last' must be true or false")
    files = tuple(
        (p if p.is_absolute() else base / p).resolve()
        for p in (Path(str(f)) for f in raw.get("parameter_files", []) or [])
    )
    for f in files:
        _require(f.is_file(), where, f"parameter file {f} does not exist")
    return NodeSpec(
        name=name,
        kind=kind,
        target=target,
        namespace=str(raw.get("namespace", "") or ""),
        parameters={**common, **_flatten(params)},
        parameter_files=files,
        remappings=tuple((str(k), str(v)) for k, v in remaps.items()),
        args=tuple(args),
        env={str(k): str(v) for k, v in env.items()},
        respawn=respawn,
        respawn_delay=float(raw.get("respawn_delay", 1.0)),
        max_respawns=int(raw.get("max_respawns", 5)),
        on_exit=on_exit,
        container=container,
        stop_last=stop_last,
    )


def parse_launch(
    data: Any, arguments: Mapping[str, str] | None = None, source: Path | None = None
) -> LaunchSpec:
    """Build a :class:`LaunchSpec` from parsed YAML (see docs/launch.md).

    Args:
        data: the YAML document.
        arguments: ``name -> value`` for the declared ``arguments`` (CLI ``name:=value``).
        source: the launch file (its folder is ``$(dirname)`` and the base of relative paths).

    Raises:
        ConfigError: the description is invalid; the message names the node and the key.
    """
    where = str(source or "launch description")
    _require(isinstance(data, dict), where, "the top level must be a mapping")
    unknown = set(data) - _TOP_KEYS
    _require(not unknown, where, f"unknown keys {sorted(unknown)} (allowed: {sorted(_TOP_KEYS)})")
    _require(data.get("version", 1) == 1, where, "only 'version: 1' is supported")
    declared = data.get("arguments", {}) or {}
    _require(isinstance(declared, dict), where, "'arguments' must be a mapping")
    given = dict(arguments or {})
    extra = set(given) - set(declared)
    _require(
        not extra,
        where,
        f"arguments {sorted(extra)} are not declared (declared: {sorted(declared)})",
    )
    base = source.parent.resolve() if source else Path.cwd()
    values: dict[str, str] = {}
    for name, decl in declared.items():
        decl = decl if isinstance(decl, dict) else {"default": decl}
        if name in given:
            values[name] = given[name]
        elif "default" in decl and decl["default"] is not None:
            # defaults may use $(env), $(dirname), $(repo) (not $(arg)); the text is kept as is
            values[name] = _SUBST_RE.sub(_Substituter({}, base)._one, str(decl["default"]))
        else:
            raise ConfigError(f"{where}: argument {name!r} has no default: pass {name}:=VALUE")
    subst = _Substituter(values, base)
    mode = data.get("mode", "processes")
    _require(mode in ("processes", "composed"), where, "'mode' must be processes or composed")
    executor = data.get("executor", "multi_threaded")
    _require(
        executor in ("multi_threaded", "single_threaded"),
        where,
        "'executor' must be multi_threaded or single_threaded",
    )
    common = _flatten(subst(data.get("parameters", {}) or {}))
    raw_nodes = data.get("nodes")
    _require(
        isinstance(raw_nodes, list) and len(raw_nodes) > 0,
        where,
        "'nodes' must be a non-empty list",
    )
    nodes = tuple(_parse_node(raw, i, subst, common, base) for i, raw in enumerate(raw_nodes))
    names = [n.name for n in nodes]
    dupes = sorted({n for n in names if names.count(n) > 1})
    _require(not dupes, where, f"node names must be unique, repeated: {dupes}")
    spec = LaunchSpec(
        nodes=nodes,
        executor=executor,
        shutdown_timeout=float(data.get("shutdown_timeout", 10.0)),
        kill_timeout=float(data.get("kill_timeout", 5.0)),
        source=source,
        domain=str(subst(data.get("domain", "auto"))),
    )
    return spec.composed() if mode == "composed" else spec


def load_launch_file(path: Path, arguments: Mapping[str, str] | None = None) -> LaunchSpec:
    """Read and validate a launch YAML file (see :func:`parse_launch`)."""
    if not path.is_file():
        raise ConfigError(f"launch file {path} not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"launch file {path} is not valid YAML: {err}") from err
    return parse_launch(data, arguments, path.resolve())


# ---------------------------------------------------------------------------------------------
# Supervision


@dataclass
class ProcessState:
    """One supervised process (a node, or a container of composed nodes).

    Attributes:
        name: the log prefix (node name, or container name).
        nodes: the specs it runs.
        argv: its command line.
        popen: the running process (None before start).
        returncode: the last exit status (None while running).
        restarts: how many times it was respawned.
        lines: every output line it printed (also in its log file).
    """

    name: str
    nodes: tuple[NodeSpec, ...]
    argv: list[str]
    env: dict[str, str]
    popen: subprocess.Popen[bytes] | None = None
    returncode: int | None = None
    restarts: int = 0
    respawn_at: float | None = None
    lines: list[str] = field(default_factory=list)
    reader: threading.Thread | None = None

    @property
    def respawn(self) -> bool:
        return len(self.nodes) == 1 and self.nodes[0].respawn

    @property
    def on_exit(self) -> OnExit:
        return "shutdown" if any(n.on_exit == "shutdown" for n in self.nodes) else "continue"

    @property
    def stop_last(self) -> bool:
        return all(n.stop_last for n in self.nodes)


def _params_file(path: Path, params: Mapping[str, Any]) -> Path:
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": dict(params)}}, sort_keys=True))
    return path


def _node_desc(n: NodeSpec) -> dict[str, Any]:
    return {
        "name": n.name,
        "namespace": n.namespace,
        "target": n.target,
        "parameters": n.parameters,
        "remappings": [list(r) for r in n.remappings],
        "parameter_files": [str(p) for p in n.parameter_files],
        "on_exit": n.on_exit,
    }


class Launch:
    """Start, supervise and stop the processes of a :class:`LaunchSpec`.

    Usage::

        with Launch(spec, RosEnv(domain_id)) as launch:
            rc = launch.wait()          # or poll() from your own loop; stop() at any time
    """

    def __init__(
        self,
        spec: LaunchSpec,
        env: RosEnv,
        *,
        log_dir: Path | None = None,
        echo: TextIO | None = sys.stdout,
        cwd: Path | None = None,
        on_line: Callable[[str, str], None] | None = None,
    ) -> None:
        self.spec = spec
        self.env = env
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.log_dir = log_dir or ros_log_root() / f"launch-{stamp}-{os.getpid()}"
        self.echo = echo
        self.cwd = cwd
        self.on_line = on_line
        self._echo_lock = threading.Lock()
        self.processes: list[ProcessState] = []
        self.failures: list[str] = []
        self.unclean: list[str] = []
        self._stopping = False
        self._stop_reason = ""
        self._hurry = threading.Event()
        self._started = False

    # -- building ------------------------------------------------------------------------------

    def _build(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        groups: dict[str, list[NodeSpec]] = {}
        singles: list[tuple[str, tuple[NodeSpec, ...]]] = []
        order: list[str] = []
        for n in self.spec.nodes:
            if n.container:
                if n.container not in groups:
                    groups[n.container] = []
                    order.append(n.container)
                groups[n.container].append(n)
            else:
                order.append(n.name)
                singles.append((n.name, (n,)))
        by_name = dict(singles) | {k: tuple(v) for k, v in groups.items()}
        taken = {n.name for n in self.spec.nodes}
        for key in order:
            nodes = by_name[key]
            if key in groups and key in taken and len(nodes) > 1:
                raise ConfigError(f"container name {key!r} is also a node name; rename one")
            argv, extra_env = self._command(key, nodes)
            python = argv[0] if nodes[0].kind == "command" else PYTHON
            env = self.env.child_env(python=python)
            env.update(extra_env)
            env[PARENT_PID_ENV] = str(os.getpid())  # node_runner: die with this process
            env[LOG_FILE_ENV] = str(self.log_dir / f"{key}.log")  # its output once we are gone
            self.processes.append(ProcessState(key, nodes, argv, env))

    def _command(self, key: str, nodes: tuple[NodeSpec, ...]) -> tuple[list[str], dict[str, str]]:
        env: dict[str, str] = {}
        for n in nodes:
            env.update(n.env)
        first = nodes[0]
        spec_file = self.log_dir / f"{key}.spec.json"
        if first.kind == "node":
            spec = {
                "kind": "nodes",
                # a node alone in its process gets the executor its own main() would use
                "executor": self.spec.executor if first.container else "single_threaded",
                "nodes": [_node_desc(n) for n in nodes],
            }
            spec_file.write_text(json.dumps(spec, indent=1))
            return [PYTHON, "-m", "glamr_ros.graph.node_runner", str(spec_file)], env
        ros_args = ["--ros-args", "-r", f"__node:={first.name}"]
        if first.namespace:
            ros_args += ["-r", f"__ns:={first.namespace}"]
        for src, dst in first.remappings:
            ros_args += ["-r", f"{src}:={dst}"]
        for f in first.parameter_files:
            ros_args += ["--params-file", str(f)]
        if first.parameters:
            pf = _params_file(self.log_dir / f"{key}.params.yaml", first.parameters)
            ros_args += ["--params-file", str(pf)]
        argv = [*first.args, *ros_args]
        if first.kind == "entry":
            spec_file.write_text(
                json.dumps({"kind": "entry", "target": first.target, "argv": argv})
            )
            return [PYTHON, "-m", "glamr_ros.graph.node_runner", str(spec_file)], env
        if first.kind == "module":
            return [PYTHON, "-m", first.target, *argv], env
        return [first.target, *argv], env

    # -- running -------------------------------------------------------------------------------

    def _say(self, prefix: str, text: str) -> None:
        if self.echo is not None:
            with self._echo_lock:
                self.echo.write(f"[{prefix}] {text}\n")
                self.echo.flush()

    def _read(self, proc: ProcessState, popen: subprocess.Popen[bytes]) -> None:
        assert popen.stdout is not None
        with open(self.log_dir / f"{proc.name}.log", "a", encoding="utf-8") as log:
            for raw in iter(popen.stdout.readline, b""):
                line = raw.decode("utf-8", errors="replace").rstrip("\n")
                proc.lines.append(line)
                log.write(line + "\n")
                log.flush()
                self._say(proc.name, line)
                if self.on_line is not None:
                    self.on_line(proc.name, line)
        popen.stdout.close()

    def _spawn(self, proc: ProcessState) -> None:
        try:
            popen = subprocess.Popen(
                proc.argv,
                env=proc.env,
                cwd=self.cwd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        except OSError as err:
            raise ConfigError(f"cannot start {proc.name!r} ({proc.argv[0]}): {err}") from err
        proc.popen, proc.returncode, proc.respawn_at = popen, None, None
        proc.reader = threading.Thread(target=self._read, args=(proc, popen), daemon=True)
        proc.reader.start()
        self._say("launch", f"started {proc.name} (pid {popen.pid}): {' '.join(proc.argv)}")

    def start(self) -> None:
        """Start every process, in the order of the description."""
        if self._started:
            return
        self._started = True
        self._build()
        self._say(
            "launch",
            f"ROS_DOMAIN_ID={self.env.domain_id}, {len(self.processes)} process(es), "
            f"logs in {self.log_dir}",
        )
        for proc in self.processes:
            self._spawn(proc)

    @property
    def running(self) -> list[ProcessState]:
        """Processes alive now."""
        return [p for p in self.processes if p.popen is not None and p.popen.poll() is None]

    def poll(self) -> int | None:
        """Handle exits and respawns; start stopping on a failure or a finished shutdown node.

        Returns:
            None while the launch goes on, else its exit status (0 ok, 1 failure).
        """
        now = time.monotonic()
        for proc in self.processes:
            if proc.respawn_at is not None:
                if self._stopping:
                    proc.respawn_at = None
                elif now >= proc.respawn_at:
                    proc.restarts += 1
                    self._spawn(proc)
                continue
            if proc.popen is None or proc.returncode is not None:
                continue
            rc = proc.popen.poll()
            if rc is None:
                continue
            proc.returncode = rc
            if proc.reader is not None:
                proc.reader.join(timeout=2.0)
            if self._stopping:
                continue
            if rc == 0:
                self._say("launch", f"{proc.name} finished")
                if proc.on_exit == "shutdown":
                    self.stop(f"{proc.name} finished")
            elif proc.respawn and proc.restarts < proc.nodes[0].max_respawns:
                self._say("launch", f"{proc.name} exited with status {rc}; respawning")
                proc.respawn_at = now + proc.nodes[0].respawn_delay
            else:
                self.failures.append(f"{proc.name} exited with status {rc}")
                self._say("launch", f"{proc.name} FAILED (exit status {rc}); stopping the others")
                self.stop(f"{proc.name} failed")
        pending = any(p.respawn_at is not None for p in self.processes)
        if self.running or pending:
            return None
        return self.returncode

    @property
    def returncode(self) -> int:
        """1 if a node failed or had to be terminated/killed, else 0."""
        return 1 if self.failures or self.unclean else 0

    def wait(self, timeout: float | None = None, interval: float = 0.05) -> int | None:
        """Supervise until every process ended (or ``timeout`` s passed: returns None)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            rc = self.poll()
            if rc is not None:
                return rc
            if deadline is not None and time.monotonic() >= deadline:
                return None
            time.sleep(interval)

    def _signal_all(self, procs: Sequence[ProcessState], sig: signal.Signals) -> None:
        for proc in procs:
            assert proc.popen is not None
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.popen.pid, sig)

    def hurry(self) -> None:
        """Cut the current stop's waiting short: go to the next signal now (a second Ctrl-C)."""
        self._hurry.set()

    def _wait_exit(self, procs: Sequence[ProcessState], timeout: float) -> list[ProcessState]:
        deadline = time.monotonic() + timeout
        alive = list(procs)
        self._hurry.clear()
        while alive and time.monotonic() < deadline and not self._hurry.is_set():
            time.sleep(0.05)
            alive = [p for p in alive if p.popen is not None and p.popen.poll() is None]
        return alive

    STOP_LAST_GRACE_S = 0.3
    """Seconds between the last of the other processes exiting and the ``stop_last`` ones'
    SIGINT: what the others published just before they exited is still being delivered."""

    def _stop_wave(self, alive: list[ProcessState], reason: str) -> None:
        """SIGINT to ``alive``, then SIGTERM after shutdown_timeout, then SIGKILL."""
        if not alive:
            return
        self._say("launch", f"stopping ({reason}): SIGINT to {', '.join(p.name for p in alive)}")
        self._signal_all(alive, signal.SIGINT)
        alive = self._wait_exit(alive, self.spec.shutdown_timeout)
        if alive:
            names = ", ".join(p.name for p in alive)
            self._say(
                "launch",
                f"{names} still running {self.spec.shutdown_timeout:g} s after SIGINT: SIGTERM",
            )
            self.unclean += [f"{p.name} needed SIGTERM" for p in alive]
            self._signal_all(alive, signal.SIGTERM)
            alive = self._wait_exit(alive, self.spec.kill_timeout)
        if alive:
            names = ", ".join(p.name for p in alive)
            self._say("launch", f"{names} ignored SIGTERM: their tracebacks to their logs "
                      f"({DUMP_SIGNAL.name}), then SIGKILL")  # fmt: skip
            self._signal_all(alive, DUMP_SIGNAL)
            time.sleep(0.5)
            self._signal_all(alive, signal.SIGKILL)
            self._wait_exit(alive, 5.0)

    def stop(self, reason: str = "stop requested") -> int:
        """Stop every process: SIGINT, then SIGTERM, then SIGKILL. Returns the exit status.

        Processes whose nodes are all ``stop_last`` go in a second wave, once the others have
        exited (a recorder then has every message the others published while stopping)."""
        if not self._stopping:
            self._stopping = True
            self._stop_reason = reason
            alive = self.running
            first = [p for p in alive if not p.stop_last]
            last = [p for p in alive if p.stop_last]
            self._stop_wave(first, reason)
            if first and last:
                time.sleep(self.STOP_LAST_GRACE_S)
            self._stop_wave([p for p in self.running if p.stop_last],
                            reason + ", the others have stopped" if first else reason)  # fmt: skip
            for proc in self.processes:
                proc.respawn_at = None
                if proc.popen is not None and proc.returncode is None:
                    proc.returncode = proc.popen.poll()
                    if proc.reader is not None:
                        proc.reader.join(timeout=2.0)
                    if proc.returncode is not None and proc.returncode not in _CLEAN_STOP:
                        self.unclean.append(
                            f"{proc.name} exited with status {proc.returncode} on stop"
                        )
        return self.returncode

    def __enter__(self) -> Launch:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop("leaving the launch context")


# ---------------------------------------------------------------------------------------------
# CLI


def parse_overrides(items: Sequence[str]) -> dict[str, str]:
    """``["bag:=x", "rate:=0"]`` -> ``{"bag": "x", "rate": "0"}``."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise ConfigError(f"launch argument {item!r} must be NAME:=VALUE")
        out[name] = value
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="launch YAML file (schema: docs/launch.md)")
    parser.add_argument("arguments", nargs="*", metavar="NAME:=VALUE", help="launch arguments")
    parser.add_argument(
        "--composed",
        action="store_true",
        help="run every node class in one process (one executor), whatever the file's mode",
    )
    parser.add_argument(
        "--domain",
        default=None,
        help="ROS_DOMAIN_ID: 'auto' leases a free one so this graph is isolated, 'inherit' uses "
        "$ROS_DOMAIN_ID (0 if unset), or a number (default: the file's 'domain', else auto)",
    )
    parser.add_argument(
        "--discovery",
        choices=["LOCALHOST", "SUBNET"],
        default="LOCALHOST",
        help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes (default LOCALHOST)",
    )
    parser.add_argument(
        "--log-dir", type=Path, default=None, help="per-node logs (default build/ros_logs/launch-*)"
    )
    parser.add_argument(
        "--quiet", action="store_true", help="do not forward node output (still logged)"
    )


def choose_domain(value: str) -> DomainLease:
    """``auto`` -> a leased free domain; ``inherit`` -> $ROS_DOMAIN_ID or 0; else that number."""
    if value == "auto":
        return lease_domain()
    if value == "inherit":
        return fixed_domain(int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    try:
        return fixed_domain(int(value))
    except ValueError as err:
        raise ConfigError(f"--domain must be auto, inherit or a number, got {value!r}") from err


def run(args: argparse.Namespace) -> int:
    spec = load_launch_file(args.file, parse_overrides(args.arguments))
    if args.composed:
        spec = spec.composed()
    lease = choose_domain(args.domain or spec.domain)
    env = RosEnv(lease.domain_id, discovery_range=args.discovery)
    launch = Launch(spec, env, log_dir=args.log_dir, echo=None if args.quiet else sys.stdout)
    requested: list[str] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        requested.append(signal.Signals(signum).name)
        if len(requested) > 1:  # again while stopping: escalate to the next signal at once
            launch.hurry()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        launch.start()
        rc: int | None = None
        while rc is None:
            if requested:
                rc = launch.stop(f"{requested[0]} received")
                break
            rc = launch.poll()
            time.sleep(0.05)
    finally:
        launch.stop("launcher exiting")
        for s, h in old.items():
            signal.signal(s, h)
        lease.release()
    problems = launch.failures + launch.unclean
    if problems:
        print(
            f"glamr launch: FAILED: {'; '.join(problems)} (logs in {launch.log_dir})",
            file=sys.stderr,
        )
    return launch.returncode
