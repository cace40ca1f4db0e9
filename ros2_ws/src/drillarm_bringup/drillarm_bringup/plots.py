"""PNG plots of one run (matplotlib, Agg backend): one figure per axis, five panels.

1. reference vs true (and measured) position; 2. tracking error r - y; 3. valve current in
mA (commanded and applied); 4. chamber pressures in MPa (true, measured dashed); 5. ESO
disturbance estimate z4 (left axis, model units) vs the true external load (right axis,
N m or N). Human-facing only: mA and MPa here, SI everywhere else.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from drillarm_msgs_py import topics

if TYPE_CHECKING:
    from .analysis import AxisData, RunData

Z4_UNITS = {"slew": "rad/s^3", "pitch": "m/s^3"}


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_axis(run: RunData, axis: str, path: Path) -> Path:
    """Write the five-panel figure of ``axis`` to ``path`` (PNG)."""
    plt = _figure()
    ax: AxisData = run.axes[axis]
    unit = topics.POSITION_UNITS[axis]
    fig, panels = plt.subplots(5, 1, figsize=(9, 12), sharex=True)
    t = ax.t
    p = panels[0]
    p.plot(t, ax.r, label="reference", lw=1.2)
    p.plot(t, ax.y, label="true position", lw=1.0)
    if np.any(np.isfinite(ax.y_meas)):
        p.plot(t, ax.y_meas, label="measured", lw=0.6, alpha=0.6)
    p.set_ylabel(f"position ({unit})")
    p.legend(loc="best", fontsize=8)
    p.set_title(f"{run.scenario} / {run.controller} / {run.mode}: {axis}")
    panels[1].plot(t, ax.r - ax.y, lw=0.8)
    panels[1].set_ylabel(f"error r - y ({unit})")
    panels[2].plot(t, ax.u * 1e3, label="commanded", lw=0.8)
    panels[2].plot(t, ax.u_applied * 1e3, label="applied", lw=0.6, alpha=0.7)
    panels[2].set_ylabel("valve current (mA)")
    panels[2].legend(loc="best", fontsize=8)
    for name, true, meas in (("p1", ax.p1, ax.p1_meas), ("p2", ax.p2, ax.p2_meas)):
        line, = panels[3].plot(t, true * 1e-6, label=f"{name} true", lw=0.8)
        if np.any(np.isfinite(meas)):
            panels[3].plot(t, meas * 1e-6, "--", color=line.get_color(), label=f"{name} measured", lw=0.5)
    panels[3].set_ylabel("pressure (MPa)")
    panels[3].legend(loc="best", fontsize=8)
    p = panels[4]
    p.plot(t, ax.z[:, 3], label="ESO z4", lw=0.8, color="tab:blue")
    p.set_ylabel(f"z4 ({Z4_UNITS[axis]})", color="tab:blue")
    q = p.twinx()
    q.plot(t, ax.load, label="true load", lw=0.8, color="tab:red")
    q.set_ylabel(f"true load ({topics.LOAD_UNITS[axis]})", color="tab:red")
    p.set_xlabel("t (s)")
    for panel in panels:
        panel.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90, metadata={"Software": None})
    plt.close(fig)
    return path


def plot_run(run: RunData, out_dir: Path) -> list[Path]:
    """One PNG per axis of the run: ``<out_dir>/<bag name>_<axis>.png``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [plot_axis(run, a, out_dir / f"{run.bag.name}_{a}.png") for a in run.axes]
