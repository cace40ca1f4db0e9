"""Measurement and command delay in the controller model; delay-compensating ESO (SPEC 4.5).

The sample the controller gets at t_k was taken at t_(k-d) (field bus, d = measurement delay
in periods), and in realtime the command computed at t_k may act only from t_(k+c) (c = command
delay, 0 offline). The compensation is the Smith predictor in state space (SPEC 4.5):

1. the ESO runs d periods in the past: its prior for t_(k-d) is corrected with y_(k-d), and its
   time update over [t_(k-d), t_(k-d+1)] uses the drive b u + w of the command that acted then
   (computed at t_(k-d-c), kept in a ring buffer of the last n = d + c drives);
2. the estimate the MPC starts from is that prior propagated with the model over the n - 1
   remaining buffered drives, i.e. the state at t_(k+c) when the new command starts to act:

       z^(k+c) = Phi_(n-1) ... Phi_1 z-(k-d+1) + sum of the G drive terms          (4.5-2)

   with Phi = Ad at the stroke of the propagated state (the pitch grid of :class:`ModelESO`);
3. pressure-aware drives (:meth:`DelayCompensatedESO.push_command`, what the controller uses):
   the buffer keeps each command's effective current and its pressure-free known terms, and
   b(p) u + xi(p) is re-evaluated every period with the newest pressure sample (4.5-3);
   :meth:`DelayCompensatedESO.predict` keeps ready drives instead (the :class:`ModelESO` call);
4. stuck prediction (4.5-5, :meth:`DelayCompensatedESO.assign_rest`): after a stuck reset the
   prediction keeps the axis at rest while the acceleration its drives build up stays within
   ``stiction_band`` (a share of F_s / M), and lets it break loose with the excess beyond.

With n = 0 every call goes straight to the wrapped :class:`ModelESO` (no arithmetic of its
own), so a controller without delay is bit for bit today's.

:class:`DriveHistory` is the same ring buffer for a scalar rate; the standstill force hold uses
it to predict the hydraulic force over the delay (SPEC 4.5, force law).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from drillarm_msgs_py import schema
from drillarm_msgs_py.schema import setting
from numba import njit

from . import kernels as K
from .eso import ModelESO, _predict, grid_index

#: Upper bound of d + c, periods (a 1 kHz loop: 0.2 s; the prediction is open loop over it).
MAX_DELAY_PERIODS = 200


@dataclass(frozen=True)
class DelayParams:
    """Delay in the controller model (SPEC 4.5). Units: control periods.

    One declaration per field (drillarm_msgs_py.schema.setting): the ROS parameter
    ``<axis>.delay.<field>`` and :meth:`validate` derive from it.
    """

    measurement_periods: int = setting(0, "Delay d of the position and pressure samples: the sample "
                                       "delivered at t_k was taken at t_(k-d) (sensor + field bus; the "
                                       "plant's sensors.delay_periods; SPEC 4.5); d + c <= MAX_DELAY_PERIODS",
                                       unit="periods", range=(0, MAX_DELAY_PERIODS), read_only=False)
    command_periods: int = setting(0, "Delay c before a command acts at the valve (realtime transport "
                                   "where it holds; 0 offline, where the plant applies the command over "
                                   "[t_k, t_k+Ts]; SPEC 4.5)", unit="periods", range=(0, MAX_DELAY_PERIODS),
                                   read_only=False)
    compensate: bool = setting(True, "Use the delay model (delayed ESO + forward prediction + force-hold "
                               "predictor); false: the controller ignores the delay, for comparison "
                               "(SPEC 4.5)",
                               read_only=False)
    stuck_band: float = setting(0.0, "Stuck prediction (Karnopp, SPEC 4.5-5): a stuck axis stays stuck "
                                "in the prediction over the delay while the force its buffered drives "
                                "build up stays within this fraction of the friction model's breakaway "
                                "force F_s (the share of the friction band assumed left); 0: the "
                                "prediction knows no stiction", unit="1", range=(0.0, 1.0), read_only=False)
    w0_delay_product: float = setting(1.0, "Cap on the ESO bandwidth over a delay: w0 (d + c) Ts <= this "
                                      "(the filtered Smith predictor's rule, no faster than the dead time; "
                                      "SPEC 4.5-6); 0: no cap", unit="1", range=(0.0, 100.0),
                                      read_only=False)

    def validate(self, prefix: str = "delay") -> DelayParams:
        """Each field against its schema, then d + c <= MAX_DELAY_PERIODS."""
        try:
            schema.validate(self)
        except ValueError as exc:
            raise ValueError(f"{prefix}: {exc}") from None
        if self.measurement_periods + self.command_periods > MAX_DELAY_PERIODS:
            raise ValueError(f"{prefix}: measurement_periods + command_periods must be <= "
                             f"{MAX_DELAY_PERIODS} periods (open-loop prediction), got "
                             f"{self.measurement_periods + self.command_periods}")
        return self

    @property
    def periods(self) -> int:
        """Periods the controller predicts over: n = d + c when compensating, else 0."""
        return self.measurement_periods + self.command_periods if self.compensate else 0


def observer_bandwidth(w0: float, delay: DelayParams, ts: float) -> float:
    """ESO bandwidth over a prediction window of n = d + c periods, rad/s (SPEC 4.5-6):
    min(w0, k / (n Ts)) with k = ``delay.w0_delay_product``; w0 itself with n = 0 or k = 0."""
    n, k = delay.periods, delay.w0_delay_product
    if n == 0 or k == 0.0:
        return float(w0)
    return min(float(w0), k / (n * ts))


@njit(cache=True)
def _buffered_drive(pv, fresh, drives, us, ws, head, n, j, pos, p1, p2):
    """Drive of buffered step j (0 = oldest) acting at position ``pos`` (4.5-3 when ``fresh``)."""
    i = (head + j) % n
    if not fresh:
        return drives[i]
    u = us[i]
    return K.model_b(pv, pos, p1, p2, u) * u + K.model_xi(pv, pos, p1, p2) + ws[i]


@njit(cache=True)
def advance_delayed(pv, ad, g, grid0, grid_step, grid_n, k_eso, z_eso, zp_eso, fresh, drives, us, ws,
                    head, n, p1, p2, x, tmp, band):
    """Steps 1-2 of the module docstring in one compiled call: the past ESO's time update over
    [t_(k-d), t_(k-d+1)] (its prior into ``zp_eso``), then the prediction (4.5-2) into ``x`` over the
    n - 1 remaining buffered drives, each with Ad, G at the stroke of the propagated state.

    ``band`` > 0 (x3 units, F_s / M): ``z_eso`` is a stuck axis at rest, and the prediction keeps it
    stuck (Karnopp, 4.5-5) while the acceleration the drives build up stays within +-band; from the
    step it leaves the band the axis moves with the excess. ``band`` = 0: the plain prediction."""
    d0 = _buffered_drive(pv, fresh, drives, us, ws, head, n, 0, z_eso[0], p1, p2)
    _predict(ad[k_eso], g[k_eso], z_eso, 1.0 * d0 + 0.0, zp_eso)   # ModelESO.predict(1, d0, 0)
    for i in range(4):
        x[i] = zp_eso[i]
    stuck = band > 0.0
    y_rest = z_eso[0]
    if stuck:
        stuck = _stick(x, y_rest, band)
    for j in range(1, n):
        k = grid_index(x[0], grid0, grid_step, grid_n)
        _predict(ad[k], g[k], x, _buffered_drive(pv, fresh, drives, us, ws, head, n, j, x[0], p1, p2), tmp)
        for i in range(4):
            x[i] = tmp[i]
        if stuck:
            stuck = _stick(x, y_rest, band)


@njit(cache=True)
def _stick(x, y_rest, band):
    """One step of the stuck prediction (4.5-5): x3 is the acceleration the net force would give;
    inside +-band friction holds the axis at y_rest, at rest; beyond it the axis breaks loose with
    the excess. Returns whether it is still stuck."""
    a = x[2]
    if abs(a) <= band:
        x[0] = y_rest
        x[1] = 0.0
        return True
    x[2] = a - band if a > 0.0 else a + band
    return False


class DriveHistory:
    """The last n values of a per-period drive (oldest first), with their running sum."""

    def __init__(self, n: int):
        self.n = int(n)
        self._v = np.zeros(max(self.n, 1))
        self._head = 0

    def reset(self, value: float = 0.0) -> None:
        self._v[:] = value
        self._head = 0

    def oldest(self) -> float:
        return float(self._v[self._head])

    def push(self, value: float) -> None:
        """Replace the oldest value by ``value`` (the newest)."""
        self._v[self._head] = value
        self._head = (self._head + 1) % self.n

    def ordered(self) -> np.ndarray:
        """Values oldest first (copy)."""
        return np.roll(self._v, -self._head)[: self.n]

    def total(self) -> float:
        return float(np.sum(self._v[: self.n]))


class DelayCompensatedESO:
    """:class:`ModelESO` run d periods in the past + forward prediction over d + c periods.

    Same interface as :class:`ModelESO` for :class:`EsoMpcController`: ``correct`` /
    ``skip_correction`` return the estimate at t_(k+c) (``z``, a view), ``predict`` takes the
    drive of the command just computed.
    """

    def __init__(self, eso: ModelESO, measurement_periods: int, command_periods: int = 0):
        DelayParams(int(measurement_periods), int(command_periods)).validate()
        self.eso = eso
        self.model, self.ts = eso.model, eso.ts
        self.d, self.c = int(measurement_periods), int(command_periods)
        self.n = self.d + self.c
        self.drives = DriveHistory(self.n)
        # pressure-aware mode (push_command): effective currents and the pressure-free known terms
        self._u = DriveHistory(self.n)
        self._w = DriveHistory(self.n)
        self._pv = eso.model.pv
        self._fresh = False
        self._z = np.zeros(4)
        self._tmp = np.zeros(4)
        self.stiction_band = 0.0
        """F_s / M, x3 units: a stuck axis stays stuck in the prediction while the acceleration its
        drives build up stays within +-band (4.5-5); 0: the plain prediction (:meth:`assign_rest`)."""

    @property
    def z(self) -> np.ndarray:
        """Estimate at t_(k+c) (n > 0) or the ESO's own corrected estimate (n = 0)."""
        return self.eso.z if self.n == 0 else self._z

    @property
    def delayed(self) -> np.ndarray:
        """The ESO's corrected estimate of t_(k-d) (a view)."""
        return self.eso.z

    def reset(self, y: float) -> None:
        """At rest at y: the ESO, the prediction and zero drives (a state at rest stays there)."""
        self.eso.reset(y)
        self.drives.reset(0.0)
        self._u.reset(0.0)
        self._w.reset(0.0)
        self._z[:] = self.eso.z

    def correct(self, y: float) -> np.ndarray:
        """Measurement update with y_(k-d) (the sample delivered now); returns z^(k+c)."""
        if self.n == 0:
            return self.eso.correct(y)
        self.eso.correct(y)
        return self._advance()

    def skip_correction(self) -> np.ndarray:
        """No sample this period: the ESO takes its prior for t_(k-d)."""
        if self.n == 0:
            return self.eso.skip_correction()
        self.eso.skip_correction()
        return self._advance()

    def correct_at(self, y: float, p1: float, p2: float) -> np.ndarray:
        """As :meth:`correct`, with the chamber pressures of the same sample (Pa): in the
        pressure-aware mode (:meth:`push_command`) every buffered drive is re-evaluated with them
        (4.5-3), the freshest pressure information there is."""
        if self.n == 0:
            return self.eso.correct(y)
        self.eso.correct(y)
        return self._advance(p1, p2)

    def skip_correction_at(self, p1: float, p2: float) -> np.ndarray:
        """As :meth:`skip_correction`, with the last valid pressures (Pa)."""
        if self.n == 0:
            return self.eso.skip_correction()
        self.eso.skip_correction()
        return self._advance(p1, p2)

    def _advance(self, p1: float = 0.0, p2: float = 0.0, band: float = 0.0) -> np.ndarray:
        # time update of the past ESO with the drive that acted over [t_(k-d), t_(k-d+1)], then the
        # prediction over the other buffered drives (advance_delayed)
        eso = self.eso
        advance_delayed(self._pv, eso._ad, eso._g, float(eso.grid[0]), eso.grid_step, eso.grid.size, eso._k,
                        eso.z, eso._zp, self._fresh, self.drives._v, self._u._v, self._w._v,
                        self.drives._head, self.n, float(p1), float(p2), self._z, self._tmp, float(band))
        return self._z

    def push_command(self, u_eff: float, w_other: float) -> None:
        """Pressure-aware time update: the command of t_k (effective current u_eff, A) and the
        known terms that do not depend on the pressures (friction feedforward, x3' units); the
        drive b(p) u + xi(p) + w_other is formed when used, with the pressures of the newest
        sample (4.5-3)."""
        self._fresh = True
        self._u.push(u_eff)
        self._w.push(w_other)
        self.drives.push(0.0)

    def predict(self, b: float, u_eff: float, w: float) -> None:
        """The command of t_k acts with drive b u_eff + w over [t_(k+c), t_(k+c+1)]."""
        if self.n == 0:
            self.eso.predict(b, u_eff, w)
            return
        self.drives.push(b * u_eff + w)

    def assign_rest(self, z_rest: np.ndarray, p1: float = 0.0, p2: float = 0.0) -> None:
        """A stuck axis (SPEC 4.2a, 4.5): it stood at rest at t_(k-d), the sample just seen, with
        ``z_rest`` = [y, 0, 0, z4]. The past ESO takes that state; the prediction to t_(k+c) is
        redone from it with the buffered commands, which may have broken the axis loose since
        (pressures in Pa, for the pressure-aware drives). With n = 0: the ESO's estimate := z_rest."""
        if self.n == 0:
            self.eso.z[:] = z_rest
            return
        rest = np.array(z_rest, dtype=float)
        self.eso.z[:] = rest
        self.eso._k = self.eso._index(float(rest[0]))
        self._advance(p1, p2, self.stiction_band)

    @property
    def prior(self) -> np.ndarray:
        return self.eso.prior

    def error_matrix(self, y: float | None = None) -> np.ndarray:
        return self.eso.error_matrix(y)

    def discretisation(self, y: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        return self.eso.discretisation(y)
