"""Start the drillarm nodes as processes, watch them, stop them cleanly.

No rclpy here: a node is found exactly as ``ros2 run <pkg> <exe>`` finds it, through the
ament index (``<prefix>/lib/<pkg>/<exe>``), and configured with ``--ros-args -p``. A
``ComposedProcess`` runs several such nodes in one process (``drillarm_bringup compose``),
each with the same ``--ros-args`` it gets in its own process.
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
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


def _param_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_param_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        # --ros-args -p parses YAML: quote strings so names like "on" stay strings.
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def ros_args(params: Mapping[str, object], params_files: Sequence[Path] = (),
             node_name: str | None = None) -> list[str]:
    """``--ros-args`` list: params files first, then ``-p key:=value`` overrides."""
    args = ["--ros-args"]
    if node_name:
        args += ["-r", f"__node:={node_name}"]
    for f in params_files:
        args += ["--params-file", str(f)]
    for k, v in params.items():
        args += ["-p", f"{k}:={_param_value(v)}"]
    return args


@dataclass
class NodeProcess:
    """One node running as its own process (own session, so a terminal Ctrl-C reaches only
    the launcher, which then stops the nodes in order)."""

    name: str
    package: str
    exe: str
    params: dict[str, object] = field(default_factory=dict)
    params_files: list[Path] = field(default_factory=list)
    log_path: Path | None = None
    proc: subprocess.Popen | None = None
    _log: object = None

    def command(self) -> list[str]:
        return [str(executable(self.package, self.exe)),
                *ros_args(self.params, self.params_files, node_name=self.name)]

    def start(self, env: Mapping[str, str] | None = None) -> None:
        cmd = self.command()
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.log_path, "w")  # noqa: SIM115 - closed in wait()
        self.proc = subprocess.Popen(cmd, env=dict(env) if env is not None else None,
                                     stdout=self._log or subprocess.DEVNULL,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def signal(self, sig: int) -> None:
        if self.alive():
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; returns the exit code."""
        for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if not self.alive():
                break
            self.signal(sig)
            try:
                self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        return self.wait(0.1)

    def wait(self, timeout_s: float | None = None) -> int | None:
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

    def tail(self, lines: int = 15) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])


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
