"""Compile the numba kernels into the cache once, after a fresh build (scripts/bootstrap.sh).

The first process that calls a kernel compiles it (~40 s of CPU for all of them) and writes it to
NUMBA_CACHE_DIR; every later process loads it in milliseconds. Without this step the first
processes of a fresh clone compile the same kernels side by side: the test suite starts several
at once (its workers, their process pools, node subprocesses), and a node started by hand spends
its first 40 s compiling. Short runs of every controller kind, both axes, the standstill hold and
the delay path reach the kernels; anything they miss still compiles on first use, as before.
"""
from __future__ import annotations

import time
from dataclasses import replace


def main() -> None:
    from drillarm_control.configs import load_config
    from drillarm_control.delay import DelayParams
    from drillarm_sim.simulate import simulate

    t0 = time.perf_counter()
    for cfg in ("pltv_mpc", "pid", "adrc"):
        for scenario in ("step_slew", "step_pitch"):
            simulate(scenario, cfg, duration_s=1.0)
    simulate("bolt_pattern", "pltv_mpc", duration_s=0.5)    # two axes, noisy sensors, the force hold
    cfg = load_config("pltv_mpc")
    dp = DelayParams(3, 1).validate()
    cfg = replace(cfg, axes={a: replace(ac, sections={**ac.sections, "delay": dp})
                             for a, ac in cfg.axes.items()})
    simulate("step_pitch", cfg, duration_s=0.5)
    print(f"[bootstrap] numba kernels compiled in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
