"""Real-time process settings of a node process: SCHED_FIFO, locked memory, CPU affinity, frozen GC.

What a robot PC runs a 1 kHz loop with (SPEC 9.1): the process's threads on the ``SCHED_FIFO``
real-time policy, so a busy normal-priority task (a compiler, a recorder, a test process) cannot
delay a sample or a command by a scheduler time slice; its memory locked (``mlockall``), so a page
fault never stalls the loop; optionally pinned to CPUs; and Python's cyclic garbage collector
frozen after start-up (``gc.freeze`` then ``gc.disable``), so no collection pause falls inside a
period. The loops allocate no reference cycles per period (messages are preallocated; numpy
temporaries are freed by reference counting), so nothing accumulates with the collector off
(``scripts/soak.py`` checks the resident set stays bounded).

Each setting that the operating system refuses (no CAP_SYS_NICE, an RLIMIT_MEMLOCK too small, a
container without real-time bandwidth) is skipped with a warning that names the setting and how
to permit it; the node then runs at normal priority. Plain Python, no rclpy: the nodes declare the
parameters (``drillarm_msgs_py.node_support.declare_realtime``) and ``run_node`` applies them.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree

PUBLICATION_MODE_VAR = "RMW_FASTRTPS_PUBLICATION_MODE"
PROFILES_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
PEER_LOSS_PROFILE = Path(__file__).with_name("fastdds_realtime.xml")
"""Fast DDS participant profile of a realtime node process (SPEC 9.1, Peer loss): a 2 s lease, so a
killed peer stops costing the survivors' SCHED_FIFO writer threads after 2 s instead of 20 s."""
REALTIME_PROCESS_ENV = {PUBLICATION_MODE_VAR: "ASYNCHRONOUS", PROFILES_VAR: str(PEER_LOSS_PROFILE)}
"""Environment of a realtime node process (SPEC 9.1, Publication and Peer loss): rmw_fastrtps
publishes from a writer thread, so a reader process that stops taking messages cannot block the
loop's ``publish`` (README, Known limitations); the plant's command age rule keeps the delay this can
add away from the valve. The profile bounds how long a killed peer stays matched. Both must be set
before the process creates its first node, hence in the environment."""
MCL_CURRENT, MCL_FUTURE = 1, 2
"""mlockall(2) flags (Linux)."""
BUSY_WAIT_RANGE_S = (0.0, 0.01)
"""realtime.busy_wait_s: 0 (sleep until each deadline) up to 10 periods of 1 ms."""
PRIORITY_RANGE = (0, 98)
"""SCHED_FIFO priority: 0 = normal scheduling (SCHED_OTHER); 99 is left to the kernel's own threads."""


@dataclass(frozen=True)
class RealtimeSettings:
    """Real-time settings of one node process: the parameters ``realtime.<field>`` (SPEC 9.1).

    Each field's ``metadata["description"]`` is its parameter description (one source of truth for
    the validation below, the ROS descriptors and the README table).
    """

    priority: int = field(default=50, metadata={"description": (
        "SCHED_FIFO priority of every thread of the node process, 1..98 (ros2_control's realtime thread "
        "uses 50); 0 = normal scheduling. Applied in clock_mode realtime only")})
    lock_memory: bool = field(default=True, metadata={"description": (
        "mlockall(MCL_CURRENT | MCL_FUTURE): no page fault inside the loop. Realtime only")})
    cpus: tuple[int, ...] = field(default=(), metadata={"description": (
        "CPU affinity of the node process (CPU numbers); empty = all CPUs. Realtime only")})
    freeze_gc: bool = field(default=True, metadata={"description": (
        "gc.collect(), gc.freeze(), gc.disable() once the node is built: no collection pause inside "
        "the loop. Realtime only")})
    busy_wait_s: float = field(default=0.0, metadata={"description": (
        "s before each deadline of the paced loop (plant_node in real time) that the loop thread "
        "waits awake instead of sleeping, so that a CPU's wake-up from idle is not on the deadline "
        "(SPEC 9.1); costs that share of a core. 0 = sleep until the deadline. Realtime only")})

    def validate(self) -> RealtimeSettings:
        lo, hi = PRIORITY_RANGE
        if not (lo <= int(self.priority) <= hi):
            raise ValueError(f"realtime.priority must be in {lo}..{hi}, got {self.priority!r}")
        ncpu = os.cpu_count() or 1
        blo, bhi = BUSY_WAIT_RANGE_S
        if not (blo <= float(self.busy_wait_s) <= bhi):
            raise ValueError(f"realtime.busy_wait_s must be in [{blo:g}, {bhi:g}] s, "
                             f"got {self.busy_wait_s!r}")
        bad = [c for c in self.cpus if not 0 <= int(c) < ncpu]
        if bad:
            raise ValueError(f"realtime.cpus must be CPU numbers in 0..{ncpu - 1}, got {list(self.cpus)!r}")
        return self


@dataclass
class RealtimeReport:
    """What :func:`apply` did: ``applied`` settings, and ``warnings`` for the ones refused."""

    applied: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> str:
        return ", ".join(self.applied) if self.applied else "normal scheduling"


def _threads() -> list[int]:
    try:
        return [int(p.name) for p in Path("/proc/self/task").iterdir()]
    except OSError:
        return [0]


def apply(settings: RealtimeSettings) -> RealtimeReport:
    """Apply ``settings`` to this process (every thread that exists now; later threads inherit)."""
    rep = RealtimeReport()
    s = settings.validate()
    if s.cpus:
        try:
            os.sched_setaffinity(0, set(s.cpus))
            for tid in _threads():
                os.sched_setaffinity(tid, set(s.cpus))
            rep.applied.append(f"CPUs {sorted(set(s.cpus))}")
        except OSError as exc:
            rep.warnings.append(f"CPU affinity {list(s.cpus)} refused ({exc.strerror}): running on all CPUs")
    if s.lock_memory:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            rep.applied.append("memory locked")
        else:
            err = os.strerror(ctypes.get_errno())
            rep.warnings.append(f"mlockall refused ({err}): memory not locked; raise RLIMIT_MEMLOCK "
                                "(ulimit -l unlimited, or memlock in /etc/security/limits.conf)")
    if s.priority > 0:
        param = os.sched_param(int(s.priority))
        try:
            for tid in _threads():
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            rep.applied.append(f"SCHED_FIFO {s.priority}")
        except OSError as exc:
            for tid in _threads():  # all threads alike: none left half real-time
                try:
                    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
            rep.warnings.append(f"SCHED_FIFO {s.priority} refused ({exc.strerror}): normal priority; grant "
                                "CAP_SYS_NICE or an rtprio limit (rtprio in /etc/security/limits.conf), or "
                                "set realtime.priority:=0 to silence this")
    if s.freeze_gc:
        gc.collect()
        gc.freeze()
        gc.disable()
        rep.applied.append("GC frozen")
    if s.busy_wait_s > 0:
        rep.applied.append(f"busy wait {s.busy_wait_s * 1e3:g} ms before deadlines")
    return rep


def process_env(clock_mode: str, environ: dict[str, str] | None = None) -> dict[str, str]:
    """The variables to add to a node process's environment for ``clock_mode`` (SPEC 9.1): the
    realtime ones that ``environ`` (default ``os.environ``) does not set already (an explicit choice
    wins, e.g. a benchmark comparing both publication modes)."""
    env = os.environ if environ is None else environ
    if clock_mode != "realtime":
        return {}
    return {k: v for k, v in REALTIME_PROCESS_ENV.items() if not env.get(k)}  # empty = unset


def lease_duration_s(profile: Path = PEER_LOSS_PROFILE) -> float:
    """The participant lease of a Fast DDS profile (``leaseDuration``), s."""
    root = ElementTree.parse(profile).getroot()
    lease = next(e for e in root.iter() if e.tag.rpartition("}")[2] == "leaseDuration")
    part = {e.tag.rpartition("}")[2]: float(e.text or 0) for e in lease}
    return part.get("sec", 0.0) + part.get("nanosec", 0.0) * 1e-9


FASTRTPS_RMWS = ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
"""The rmw implementations that read both variables of REALTIME_PROCESS_ENV."""


def environment_warnings(environ: dict[str, str] | None = None) -> list[str]:
    """Warnings for a realtime process started without the environment of :func:`process_env`."""
    env = os.environ if environ is None else environ
    if (env.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp") not in FASTRTPS_RMWS:
        return []  # another rmw: its own transport and discovery settings
    out = []
    mode = env.get(PUBLICATION_MODE_VAR, "")
    if mode.upper() != "ASYNCHRONOUS":
        out.append(f"{PUBLICATION_MODE_VAR} is {mode or 'unset'}: with synchronous publication a reader "
                   "process that stops taking messages can block this node's publish() for up to 1 s "
                   f"(README, Known limitations); start realtime nodes with {PUBLICATION_MODE_VAR}="
                   "ASYNCHRONOUS (the launcher does)")
    profile = env.get(PROFILES_VAR, "")
    if not profile or not Path(profile).is_file():
        what = "unset" if not profile else f"{profile!r}, which is not a file"
        out.append(f"{PROFILES_VAR} is {what}: if this process dies, its peers keep it matched for Fast "
                   "DDS's default 20 s lease and their real-time writer threads keep sending to it (README, "
                   f"Known limitations); start realtime nodes with {PROFILES_VAR}={PEER_LOSS_PROFILE} (the "
                   "launcher does)")
    return out
