"""ESO + LTV-MPC with friction feedforward and dead-zone compensation (SPEC 4.1, 4.2).

One period (``step``), with the measurement of t_k and the reference preview:

1. ESO measurement update with y_k (dropout: the prior is used, counted);
2. known terms: pitch leakage xi(p1, p2) from the measured pressures, friction
   feedforward along the reference preview (:mod:`friction_ff`);
3. standstill supervision (:class:`StandstillSupervisor`, see below);
4. LTV-MPC increment du_0 (:mod:`ltv_mpc`), u = u(k-1) + du_0 (effective current);
5. dead-zone compensation i = u + u_c(u) (:mod:`deadzone`), clamp to +-u_max and to
   |i - i(k-1)| <= du_max (so the *commanded* current respects the SPEC 4.2 rate too);
6. ESO time update with the effective current the valve really gives for i.

Standstill (SPEC 4.2a, the pitch stick-slip hunting). Near zero speed the plant sticks;
a position-only ESO then sees no motion whatever the valve does, so its disturbance state
z4 integrates the force the stuck friction absorbs, the MPC pushes against that
"disturbance", the chamber pressure ramps up until breakaway, the axis jumps by about
2 (F_s - F_c) / k_h (~40 um on the cylinder) past the target, sticks again, and the cycle
repeats. The supervisor breaks that loop when the reference stands still over the whole
preview and the axis has settled inside a small window around it:

- the disturbance estimate z4 is frozen (stuck friction is not a disturbance);
- the MPC regulates to the position where the axis stands (not to the target), so it only
  keeps the hydraulic force where it is: u = -(xi + z4)/b, which is exactly the leakage
  make-up flow (pitch: xi from the measured pressures; slew: the load leakage in z4).
Hold ends (hysteresis) when the error leaves the larger exit window or the reference
preview starts to move, so the preview re-engages tracking before the move begins.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import kernels as K
from .base import check_reference, finite_measurement, safe_current
from .deadzone import DeadZoneCompensator
from .eso import ModelESO
from .friction_ff import FrictionFeedforward
from .ltv_mpc import LTVMPC
from .model import AxisModel


@dataclass(frozen=True)
class StandstillParams:
    """Standstill supervision (SPEC 4.2a). Units: rad or m, rad/s or m/s, periods."""

    enabled: bool = True
    """Switch."""
    window: float = 1e-5
    """Enter hold when |r - y| stays below this (rad or m)."""
    exit_window: float = 3e-5
    """Leave hold when |r - y| exceeds this (rad or m); must be >= window."""
    velocity: float = 1e-3
    """Enter hold only while |z2| (estimated velocity) is below this (rad/s or m/s)."""
    settle_periods: int = 20
    """Conditions must hold this many consecutive periods before hold is entered."""
    stuck_tol: float = 1e-9
    """|y_k - y_(k-1)| at or below this counts as 'not moving' (rad or m)."""
    stuck_periods: int = 3
    """Consecutive 'not moving' periods after which the axis is taken as stuck."""
    z4_tau: float = 0.2
    """Time constant of the slow disturbance estimate used while stuck, s."""
    stuck_reset: bool = True
    """While stuck, reset the ESO to rest at the measurement with the slow z4."""

    def validate(self, prefix: str = "standstill") -> StandstillParams:
        for name in ("window", "exit_window", "velocity"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{prefix}: {name} must be a finite number > 0, got {v!r}")
        if self.exit_window < self.window:
            raise ValueError(f"{prefix}: exit_window ({self.exit_window}) must be >= window ({self.window})")
        if not (math.isfinite(self.stuck_tol) and self.stuck_tol >= 0):
            raise ValueError(f"{prefix}: stuck_tol must be >= 0, got {self.stuck_tol!r}")
        if not (math.isfinite(self.z4_tau) and self.z4_tau > 0):
            raise ValueError(f"{prefix}: z4_tau must be a time > 0 s, got {self.z4_tau!r}")
        if not isinstance(self.stuck_periods, int) or self.stuck_periods < 1:
            raise ValueError(f"{prefix}: stuck_periods must be an integer >= 1, got {self.stuck_periods!r}")
        if not isinstance(self.settle_periods, int) or self.settle_periods < 1:
            raise ValueError(f"{prefix}: settle_periods must be an integer >= 1, got {self.settle_periods!r}")
        return self


class StandstillSupervisor:
    """Hold-mode state machine (see module docstring)."""

    def __init__(self, params: StandstillParams):
        self.p = params.validate()
        self.reset()

    def reset(self) -> None:
        self.holding = False
        self.count = 0
        self.entries = 0

    def update(self, ref: np.ndarray, n: int, y: float, v_est: float) -> bool:
        if not self.p.enabled:
            return False
        r0 = ref[0]
        still = bool(np.all(ref[: n + 1] == r0))
        err = abs(r0 - y)
        if self.holding:
            if not still or err > self.p.exit_window:
                self.holding = False
                self.count = 0
        else:
            if still and err < self.p.window and abs(v_est) < self.p.velocity:
                self.count += 1
                if self.count >= self.p.settle_periods:
                    self.holding = True
                    self.entries += 1
            else:
                self.count = 0
        return self.holding


class EsoMpcController:
    """ESO + LTV-MPC (+ friction feedforward, dead-zone compensation, standstill hold)."""

    def __init__(self, model: AxisModel, eso: ModelESO, mpc: LTVMPC, friction: FrictionFeedforward,
                 deadzone: DeadZoneCompensator, standstill: StandstillParams, ts: float,
                 max_dropouts: int = 50):
        self.model, self.eso, self.mpc, self.friction, self.dz = model, eso, mpc, friction, deadzone
        self.ts = float(ts)
        self.preview = mpc.params.Np
        self.supervisor = StandstillSupervisor(standstill)
        self.sp = standstill
        self.max_dropouts = int(max_dropouts)
        self.du_max = mpc.params.du_max
        self._w = np.zeros(self.preview)
        self._ref_eff = np.zeros(self.preview + 1)
        self.diagnostics: dict = {}
        self.reset(0.5 * (model.y_min + model.y_max), model.p_s / 2, model.p_s / 2)

    def reset(self, position: float, p1: float, p2: float) -> None:
        self.eso.reset(float(position))
        self.mpc.reset()
        self.supervisor.reset()
        self.u = 0.0          # effective current of the last period, A
        self.i = 0.0          # commanded current of the last period, A
        self.r_prev: float | None = None
        self.z4_hold = 0.0
        self.dropouts = 0
        self.dropouts_in_row = 0
        self.y_prev = float(position)
        self.stuck_count = 0
        self.z4_slow = 0.0
        self.steps = 0
        self.diagnostics = {"status": "ok", "solve_time_s": 0.0, "fallbacks": 0, "z": self.eso.z.tolist(),
                            "rejected_inputs": 0, "holding": False}

    def step(self, position: float, p1: float, p2: float, ref: np.ndarray) -> float:
        t0 = time.perf_counter()
        r = check_reference(ref, self.preview)
        n = self.preview
        status = "ok"
        if finite_measurement(position, p1, p2):
            z = self.eso.correct(float(position))
            self.dropouts_in_row = 0
            self._p1, self._p2 = float(p1), float(p2)
        else:
            z = self.eso.skip_correction()
            self.dropouts += 1
            self.dropouts_in_row += 1
            status = "rejected_input"
            if not hasattr(self, "_p1"):
                self._p1 = self._p2 = self.model.p_s / 2
        pm1, pm2 = self._p1, self._p2
        stuck = False
        if status == "ok" and self.sp.enabled:
            y = float(position)
            self.stuck_count = self.stuck_count + 1 if abs(y - self.y_prev) <= self.sp.stuck_tol else 0
            self.y_prev = y
            stuck = self.stuck_count >= self.sp.stuck_periods
            if stuck and self.sp.stuck_reset:
                z[0], z[1], z[2] = y, 0.0, 0.0
                z[3] = K.stuck_disturbance(self.model.pv, pm1, pm2)
            elif not stuck:
                self.z4_slow += min(self.ts / self.sp.z4_tau, 1.0) * (float(z[3]) - self.z4_slow)
        if self.dropouts_in_row > self.max_dropouts or not np.all(np.isfinite(z)):
            # no usable measurement for too long (or a broken estimate): close the valve
            self.u = 0.0
            self.i = 0.0
            self.eso.reset(float(position) if math.isfinite(position) else float(z[0]))
            self.mpc.reset()
            self.diagnostics = {"status": "sensor_lost" if status != "ok" else "estimator_reset",
                                "solve_time_s": time.perf_counter() - t0, "fallbacks": self.mpc.fallbacks,
                                "z": self.eso.z.tolist(), "rejected_inputs": self.dropouts, "holding": False}
            return 0.0
        r_prev = self.r_prev if self.r_prev is not None else 2.0 * r[0] - r[1]
        self.friction.sequence(r, r_prev, self.ts, n, self._w)
        self.r_prev = float(r[0])
        y_est = float(z[0])
        holding = self.supervisor.update(r, n, float(position) if status == "ok" else y_est, float(z[1]))
        ref_eff = self._ref_eff
        if holding:
            self.z4_hold = K.stuck_disturbance(self.model.pv, pm1, pm2)
            z[3] = self.z4_hold
            ref_eff[:] = y_est
            w_seq = self._w * 0.0
        else:
            ref_eff[:] = r[: n + 1]
            w_seq = self._w
        self._holding_prev = holding
        du = self.mpc.solve(z[:3].copy(), float(z[3]), self.u, pm1, pm2, w_seq, ref_eff)
        u_des = self.u + du
        i = self.dz.command(u_des)
        i = min(max(i, self.i - self.du_max), self.i + self.du_max)
        i = safe_current(i, self.model.u_max)
        self.i = i
        self.u = self.dz.inverse(i)
        u_eff = self.dz.effective(i)
        b = K.model_b(self.model.pv, y_est, pm1, pm2, u_eff)
        w0 = K.model_xi(self.model.pv, y_est, pm1, pm2) + w_seq[0]
        if self.friction.at_state:
            w0 += K.friction_accel_term(self.model.pv, float(z[1]), float(z[2]))
        self.eso.predict(b, u_eff, w0)
        if holding:
            self.eso._zp[3] = self.z4_hold
        self.steps += 1
        info = self.mpc.last_info
        if info.get("fallback"):
            status = "fallback" if status == "ok" else status
        self.diagnostics = {
            "status": status, "solve_time_s": time.perf_counter() - t0,
            "osqp_solve_time_s": info.get("osqp_solve_time_s", 0.0), "qp_status": info.get("qp_status"),
            "osqp_run_time_s": info.get("osqp_run_time_s", 0.0),
            "fallbacks": self.mpc.fallbacks, "iterations": info.get("iterations", 0),
            "z": z.tolist(), "rejected_inputs": self.dropouts, "holding": holding,
            "u_effective_A": self.u, "stuck": stuck, "friction_ff": float(self._w[0]),
            "hold_entries": self.supervisor.entries,
        }
        return i

    def _was_holding(self) -> bool:
        return getattr(self, "_holding_prev", False)
