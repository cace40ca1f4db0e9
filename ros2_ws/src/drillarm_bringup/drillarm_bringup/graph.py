"""Start the drillarm nodes as processes, watch them, stop them cleanly.

No rclpy here: a node is found exactly as ``ros2 run <pkg> <exe>`` finds it, through the
ament index (``<prefix>/lib/<pkg>/<exe>``), and configured with ``--ros-args -p``. A
``ComposedProcess`` runs several such nodes in one process (``drillarm_bringup compose``),
each with the same ``--ros-args`` it gets in its own process.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import KW_ONLY, dataclass, field
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix


def executable(package: str, name: str) -> Path:
    """``<prefix>/lib/<package>/<name>`` as ``ros2 run`` resolves it; FileNotFoundError if absent."""
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError as exc:
        raise FileNotFoundError(
            f"package {package!r} is not in AMENT_PREFIX_PATH; build the workspace and "
            "source ros2_ws/install/setup.bash (./run.sh does both)") from exc
    path = Path(prefix) / "lib" / package / name
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f"{path} is missing or not executable")
    return path


def param_value(value: object) -> str:
    """A Python value as ``-p name:=value`` text. ``--ros-args -p`` parses YAML: strings are quoted
    so that names like 'on' or '1e3' stay strings, and a float always reads back as a double."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(param_value(v) for v in value) + "]"
    if isinstance(value, float):
        r = repr(value)
        return r if any(c in r for c in ".einfa") else r + ".0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    raise TypeError(f"cannot pass {value!r} as a ROS parameter")


def ros_args(params: Mapping[str, object] | None = None, params_files: Sequence[str | Path] = (),
             node_name: str | None = None, log_level: str | None = None) -> list[str]:
    """``--ros-args`` list: the node-name remap, log level, params files, then ``-p key:=value``
    overrides (later ones win, as with ``ros2 run``)."""
    args = ["--ros-args"]
    if node_name:
        args += ["-r", f"__node:={node_name}"]
    if log_level:
        args += ["--log-level", log_level]
    for f in params_files:
        args += ["--params-file", str(f)]
    for k, v in (params or {}).items():
        args += ["-p", f"{k}:={param_value(v)}"]
    return args


@dataclass
class Process:
    """A command run as its own process: its own session, so a terminal Ctrl-C reaches only
    the parent (the launcher, which then stops its nodes in order) and a kill takes the process
    group; stdout and stderr go to ``log_path``. The launcher's nodes and the tests' processes
    (nodes and README command lines) are all this class."""

    name: str
    _: KW_ONLY
    argv: list[str] = field(default_factory=list)
    log_path: Path | None = None
    cwd: Path | None = None
    stop_timeout_s: float = 10.0
    """How long :meth:`stop` waits after SIGINT before it escalates, s."""
    proc: subprocess.Popen | None = None
    _log: object = None

    def command(self) -> list[str]:
        return list(self.argv)

    def start(self, env: Mapping[str, str] | None = None) -> None:
        cmd = self.command()
        if self.log_path is not None:
            self.log_path = Path(self.log_path)
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.log_path, "wb")  # noqa: SIM115 - closed in wait()
        self.proc = subprocess.Popen(cmd, env=dict(env) if env is not None else None, cwd=self.cwd,
                                     stdout=self._log or subprocess.DEVNULL,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    running = alive

    def signal(self, sig: int) -> None:
        if self.alive():
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def kill(self, timeout_s: float = 10.0) -> int | None:
        """SIGKILL to the whole process group (its own session: children too); the exit code."""
        if self.alive():
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return self.wait(timeout_s)

    def stop(self, timeout_s: float | None = None) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL to the group; returns the exit code."""
        first = self.stop_timeout_s if timeout_s is None else timeout_s
        for sig, wait in ((signal.SIGINT, first), (signal.SIGTERM, 3.0)):
            if not self.alive():
                break
            self.signal(sig)
            try:
                self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        if self.alive():
            return self.kill()
        return self.wait(0.1)

    def interrupt(self, timeout_s: float = 60.0) -> int | None:
        """Ctrl-C as a user gives it: SIGINT, and the exit code within ``timeout_s``; None if it
        hung (it is then killed)."""
        self.signal(signal.SIGINT)
        rc = self.wait(timeout_s)
        if rc is None:
            self.kill()
        return rc

    def wait(self, timeout_s: float | None = None) -> int | None:
        """The exit code, or None if still running after ``timeout_s``."""
        if self.proc is None:
            return None
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        if self._log is not None:
            self._log.close()
            self._log = None
        return rc

    def output(self) -> str:
        """Everything the process wrote so far."""
        if self.log_path is None:
            return ""
        try:
            return Path(self.log_path).read_text(errors="replace")
        except FileNotFoundError:
            return ""

    def tail(self, lines: int = 15) -> str:
        return "\n".join(self.output().splitlines()[-lines:])

    def wait_for_output(self, pattern: str, timeout_s: float = 60.0) -> re.Match | None:
        """First match of the regex ``pattern`` in the output (None on timeout or exit without it)."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            m = rx.search(self.output())
            if m or time.monotonic() > deadline:
                return m
            if not self.alive():
                return rx.search(self.output())
            time.sleep(0.05)

    def __enter__(self) -> Process:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


@dataclass
class NodeProcess(Process):
    """One node as ``ros2 run <package> <exe> --ros-args ...`` starts it. ``name`` is also the
    node name it is remapped to (``remap``); ``extra_args`` follow the ROS arguments."""

    package: str
    exe: str
    params: dict[str, object] = field(default_factory=dict)
    params_files: list[Path] = field(default_factory=list)
    _: KW_ONLY
    remap: bool = True
    log_level: str | None = None
    extra_args: list[str] = field(default_factory=list)

    def command(self) -> list[str]:
        return [str(executable(self.package, self.exe)),
                *ros_args(self.params, self.params_files, node_name=self.name if self.remap else None,
                          log_level=self.log_level), *self.extra_args]


@dataclass
class ComposedProcess(NodeProcess):
    """Several nodes in one process and one executor (``ros2 run drillarm_bringup compose``):
    each ``member`` keeps the name, parameters and params files of its own process."""

    members: list[NodeProcess] = field(default_factory=list)
    compose_args: list[str] = field(default_factory=list)
    """The composer's own options (``--grace S``, ``--fault-raise NODE@T``)."""

    def command(self) -> list[str]:
        cmd = [str(executable(self.package, self.exe)), *self.compose_args]
        for m in self.members:
            executable(m.package, m.exe)  # the node is installed as for ros2 run
            cmd += ["--node", f"{m.package}/{m.exe}", *ros_args(m.params, m.params_files, node_name=m.name)]
        return cmd


def wait_any_exit(nodes: Sequence[NodeProcess], timeout_s: float, poll_s: float = 0.05) -> NodeProcess | None:
    """First node that has exited within ``timeout_s``, else None."""
    deadline = time.monotonic() + timeout_s
    while True:
        for n in nodes:
            if not n.alive():
                return n
        if time.monotonic() >= deadline:
            return None
        time.sleep(poll_s)
