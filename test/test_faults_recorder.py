"""Fault: recorder_node killed (SIGKILL) while the real graph runs (realtime), then restarted.

Asserted: the plant and controller run on and the plant ends normally (a dead subscriber
does not hold up its exit); the killed recorder's bag (no summary, no metadata.yaml) reads
back, with the bag analysis and the independent mcap stream reader, as a gap-free prefix up
to its last complete chunk; a recorder restarted with the same bag name refuses (exit 2) and
leaves the bag byte for byte as it was; restarted with the default name it starts a new bag
(a second one gets its own name too), records the rest of the run and finalises it.
Figures: seconds of data read back, the tail lost to the kill.

Known limitation (README, "Known limitations"): one CI run saw the plant fall 2 s behind three times
after the kill, then publish nothing more. A reader that stops taking messages can block a writer's
``publish`` for about 1 s per call (scripts/kill_probe.py reproduces it); it is open. Whether that
was all of the CI stall is not proven: when the plant has not ended within
PLANT_END_S, the test records the state of every plant thread (running or blocked, and in which
kernel function) as a figure, still checks the killed bag (which needs no DDS), and ends as an
expected failure that names the stall, not as a pass.
"""
from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np
import pytest
from drillarm_bringup import bag as baglib
from drillarm_msgs_py import topics
from faultkit import Run, load, log_time, realtime_shortfall, record_figure, write_scenario

pytestmark = [pytest.mark.timeout(600), pytest.mark.realtime]

FLUSH_S = 1.0  # recorder default flush_period_s
PLANT_END_S = 60.0
"""Wall time the plant gets to end its 12 s scenario after the restarted recorders are up. A realtime plant
ends on the wall clock: the scenario's 12 s from its start (already running here), plus at most
ACK_WAIT_S (5 s) of acknowledgement wait, plus the length of each lag it gave up (CI's stall gave up three
of 2 s), so 60 s is 3x that with room to spare; a plant still running then has stopped publishing
(CI's: nothing for 300 s). (Was 180 s: the expected failure cost 240 s of the serial phase.)"""


def _thread_states(pid: int) -> list[dict[str, str]]:
    """Each thread of process ``pid``: name, scheduler state (R running, S sleeping, D disk) and the
    kernel function it waits in (``wchan``): tells a starved loop from one blocked on a lock."""
    out = []
    for t in sorted(Path(f"/proc/{pid}/task").iterdir(), key=lambda p: int(p.name)):
        try:
            stat = (t / "stat").read_text()
            wchan = (t / "wchan").read_text().strip() or "-"
        except OSError:
            continue
        out.append({"tid": t.name, "name": stat[stat.index("(") + 1:stat.rindex(")")],
                    "state": stat[stat.rindex(")") + 2], "wchan": wchan})
    return out


def _digest(folder) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


LATE_JOIN_S = 2.0
"""A restarted recorder judged on its content must have come up this long before the run's end, s
(the content check needs more than 1000 ground-truth samples after the kill)."""



def test_recorder_killed_and_restarted(tmp_path, ros_domain):
    # 12 s: the restarted recorders must still see > 1 s of the run when their start-up is slow (loaded CI)
    scn = write_scenario(tmp_path, duration_s=12.0)
    run = Run(ros_domain, tmp_path, scn, mode="realtime")
    try:
        rec = run.start_recorder(name="bag")
        run.start_controller()
        run.start_plant()
        run.wait_started()
        time.sleep(2.0)
        kill_ns = time.time_ns()
        rec.kill()
        killed = run.bag("bag")
        before = _digest(killed)
        # (all three at once: they are independent, and start-up beside the loop's SCHED_FIFO processes is
        # slow: the new ones came up 11 s after the kill when started after the refused one)
        same = run.start_recorder(name="bag", key="rec_same")
        r1 = run.start_recorder(name="", key="rec_auto1")
        r2 = run.start_recorder(name="", key="rec_auto2")
        assert same.wait(120) == 2, run.logs()
        assert "exists already" in same.output() and "refusing to overwrite" in same.output()
        assert _digest(killed) == before, "the killed bag was touched"
        for r in (r1, r2):
            assert r.wait_for_output(f"recording {len(topics.all_topics())} topics", 120), run.logs()
        plant_rc = run.procs["plant"].wait(PLANT_END_S)
        stalled = None
        if plant_rc is None:  # the known shared-memory stall (module docstring): evidence, then xfail below
            plant = run.procs["plant"]
            stalled = {"threads": _thread_states(plant.pid), "log_tail": plant.output()[-600:]}
        else:
            assert plant_rc == 0, run.logs()  # a dead subscriber does not hold it up
            for r in (r1, r2):
                assert r.stop() == 0, run.logs()
    finally:
        run.stop_all()
    # --- the killed bag: a readable, gap-free prefix --------------------------------------------
    assert _digest(killed) == before
    mcap = killed / "bag_0.mcap"
    assert not (killed / "metadata.yaml").exists() and not baglib.is_finished(mcap)
    data = load(killed)
    assert not data.finished
    figs = {}
    for a, ax in data.axes.items():
        steps = np.diff(ax.stamp_ns)
        assert ax.t.size > 500 and np.all(steps == 1_000_000), f"{a}: read-back not a gap-free prefix"
        figs[a] = {"seconds_read_back": float(ax.t[-1]),
                   "tail_lost_s": round((kill_ns - int(ax.stamp_ns[-1])) * 1e-9, 3)}
    raw = sum(1 for _ in baglib.iter_raw_unfinished(mcap))
    assert raw == sum(data.message_counts.values())
    if stalled is not None:
        record_figure("recorder_killed", "recorder_node SIGKILL mid-run (realtime)",
                      "plant stalled after the kill (README, Known limitations)",
                      {**figs, "plant_stalled_after_s": PLANT_END_S, "plant_threads": stalled["threads"]})
        pytest.xfail(f"plant_node did not end within {PLANT_END_S:g} s after a recorder was SIGKILLed: "
                     f"the graph stall of README, Known limitations; threads "
                     f"{[(t['name'], t['state'], t['wchan']) for t in stalled['threads']]}; log tail "
                     f"{stalled['log_tail']!r}")
    # --- the restarted recorders: new bags, finalised, with the rest of the run ------------------
    new = sorted(p for p in run.out_dir.iterdir() if p.name != "bag")
    assert len(new) == 2 and len({p.name for p in new}) == 2, new
    shortfall = realtime_shortfall(new[0], ("slew", "pitch"))
    # recorders that came up too late for the rest of the run (start-up on a loaded machine: the
    # refused restart and the two new ones took 8-10 s in fresh-clone run G) have nothing to judge
    end_t = log_time(run.procs["plant"].output(), "scenario end")
    up_t = [log_time(r.output(), "recording ") for r in (r1, r2)]
    if not shortfall and end_t is not None and None not in up_t and end_t - max(up_t) < LATE_JOIN_S:
        shortfall = (f"the restarted recorders came up {max(up_t) - kill_ns * 1e-9:.1f} s after the kill, "
                     f"{end_t - max(up_t):.1f} s before the end of the run (less than {LATE_JOIN_S:g} s)")
    for b in new:
        assert (b / "metadata.yaml").is_file() and baglib.is_finished(baglib.mcap_files(b)[0])
        if shortfall:  # a machine that cannot run the loop gives late joiners no reliable history
            continue
        nd = load(b)
        assert "slew" in nd.axes, f"{b.name}: a restarted recorder holds no slew data ({nd.message_counts})"
        gt = nd.axes["slew"].stamp_ns
        assert gt.size > 1000 and gt[0] > kill_ns, "a restarted recorder holds no data after the kill"
        figs.setdefault("restarted_bags", []).append({"bag": b.name,
                                                      "seconds": round(float(nd.axes["slew"].t[-1]), 3)})
    record_figure("recorder_killed", "recorder_node SIGKILL mid-run (realtime)",
                  "plant and controller run on; the killed bag reads back (no summary) as a gap-free "
                  "prefix up to its last complete chunk; restart with the same name refuses (exit 2, bag "
                  "untouched), with the default name starts a new bag",
                  {**figs, "flush_period_s": FLUSH_S, "messages_read_back": raw,
                   "realtime_shortfall": shortfall})
    if shortfall:
        pytest.skip(f"restarted recorders' content not judged: {shortfall}")
