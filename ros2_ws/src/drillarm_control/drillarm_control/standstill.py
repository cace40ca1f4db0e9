"""Standstill under stiction: stuck detection, force hold, slip re-centring (SPEC 4.2a).

Why a hold mode at all. When the reference stands still the plant sticks (SPEC 2.2,
Karnopp: v = 0 exactly while |F_h - F_L| <= F_s). A stuck axis shows no motion whatever the
valve does, so a position loop sees a constant error, keeps pumping, and the hydraulic force
ramps until breakaway; the axis then jumps by about 2 (F_s - F_f(v)) / k_h (20..30 um on the
cylinder, k_h = m_c w_h^2 ~ 7e6 N/m), sticks again, and hunts (SPEC 4.2a). No feedback at
1 kHz can stop a slip once it has begun: the Stribeck slope makes it e-fold in < 1 ms.

So once the axis has settled inside a window around a still reference the supervisor stops
regulating *position* and regulates the *hydraulic force* F_h instead, which the chamber
pressures measure directly and which friction does not enter (no hunting):

    F_h = A_1 p_1 - A_2 p_2   (pitch, N on the piston)
    F_h = D_m (p_1 - p_2)     (slew, N m on the motor shaft, where T_s acts)

With the axis at rest the model of SPEC 3 gives dF_h/dt = M (b u + w_s), M = m_c or n J_t,
w_s = the known leakage term (``kernels.model_xi`` + ``kernels.stuck_disturbance``), so the
force law

    u = ((F* - F_h) / (M tau_F) - w_s) / b                                   (1)

drives F_h to the target F* with time constant tau_F (and supplies the leakage make-up).

Load changes while stuck are invisible (the piston does not move, the pressures do not
change), but a slip reveals the load: at breakaway in direction s = sgn(dy),
F_h - F_L = s F_s exactly (SPEC 2.2), so F_L = F_h - s F_s. On a detected slip the target
jumps to that load, plus a lead beta F_s in the direction the load was moving:

    F* = F_h - s (1 + beta) F_s                                              (2)

This arrests the slip (the net force reverses within 2-3 periods) and re-centres the
friction band on the load, so a load that swings by more than the stiction margin (paper_pitch:
500 N sine vs F_s = 450 N) costs one short slip per half period instead of a ratchet.
F_s is the friction model's breakaway force: with the friction model switched off
(pltv_mpc_nofric) F_s = 0, the target stays at the pre-slip force, and the hold is a plain
"keep the force" hold - the ablation is exactly the friction model.

Nudges. An axis that stuck a few um off the target (the last slip of the low-speed approach
decides where) is moved by a deliberate, arrested slip: the target ramps towards breakaway
in the direction of the target,

    dF*/dt = s nudge_rate F_s                                                (3)

and the slip it causes is arrested by (2) once it has covered ``nudge_stop`` of the offset.
Nudging needs F_s (off without the friction model), stops after a nudge that did not reduce
the offset, and waits ``nudge_wait`` after a load-driven slip (no nudging against a load
that is still moving, e.g. the sine of paper_pitch).

Exit. The hold ends when the reference preview moves (the MPC takes over before the move
starts), or when the axis is beyond ``exit_window`` once it is stuck again (a sliding axis
is not handed to the MPC mid-slip: the ESO has not followed the jump), or at once beyond
three exit windows or after 50 ms of sliding (the arrest failed). An axis stuck outside the
entry window with no nudge left re-tracks as well.

Noise. With real sensors (SPEC 2.6: 1 um resolution + 1 um noise) a "position unchanged"
test with a fixed tolerance either never fires or fires while moving. The measurement noise
sigma is estimated online from second differences (var(y_k - 2 y_k-1 + y_k-2) = 6 sigma^2
for white noise; a smooth trajectory contributes a Ts^2, negligible), robustly (clipped at
4 sigma), and every tolerance is max(configured tol, noise_k sigma). With ideal sensors the
estimate stays ~0 and the configured tolerances apply exactly.

Units: positions rad (slew gear) or m (pitch), forces N m (slew motor shaft) or N, s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from drillarm_msgs_py import schema
from drillarm_msgs_py.schema import setting

from . import kernels as K
from .model import AxisModel


@dataclass(frozen=True)
class StandstillParams:
    """Standstill supervision (SPEC 4.2a). Units: rad or m, rad/s or m/s, s, periods.

    One declaration per field (drillarm_msgs_py.schema.setting): the ROS parameter
    ``<axis>.standstill.<field>`` and :meth:`validate` derive from it.
    """

    enabled: bool = setting(True, "Standstill supervision on: stuck detection, the ESO stuck reset and the "
                            "hold (SPEC 4.2a)", read_only=False)
    window: float = setting(1e-5, "Enter the hold when |r - y| stays below this (SPEC 4.2a)", unit="rad or m",
                            range=(0.0, 1.0), open_low=True, read_only=False)
    exit_window: float = setting(3e-5, "Leave the hold when |r - y| exceeds this; must be >= window "
                                 "(SPEC 4.2a)", unit="rad or m", range=(0.0, 1.0), open_low=True,
                                 read_only=False)
    velocity: float = setting(1e-3, "Enter the hold only while the estimated velocity |z2| is below this "
                              "(SPEC 4.2a)", unit="rad/s or m/s", range=(0.0, 10.0), open_low=True,
                              read_only=False)
    settle_periods: int = setting(20, "The hold conditions must hold this many consecutive periods "
                                  "before the hold is entered (SPEC 4.2a)", unit="periods",
                                  range=(1, 100_000), read_only=False)
    stuck_tol: float = setting(1e-9, "A span of the last stuck_periods + 1 measured positions at or below "
                               "this counts as not moving; effective max(stuck_tol, noise_k sigma) "
                               "(SPEC 4.2a)", unit="rad or m", range=(0.0, 1.0), read_only=False)
    stuck_periods: int = setting(3, "Periods the position must stay inside the tolerance before the axis is "
                                 "taken as stuck (SPEC 4.2a)", unit="periods", range=(1, 100_000),
                                 read_only=False)
    stuck_reset: bool = setting(True, "While stuck, reset the ESO to rest at the measured position (no z4 "
                                "wind-up on stiction, SPEC 4.2a)", read_only=False)
    force_hold: bool = setting(True, "Hold by hydraulic-force control with slip re-centring; false: the MPC "
                               "regulates to where the axis stands with the disturbance estimate frozen "
                               "(earlier design; SPEC 4.2a)", read_only=False)
    force_tau: float = setting(0.005, "Time constant tau_F of the force law of the hold (SPEC 4.2a)",
                               unit="s",
                               range=(0.0, 10.0), open_low=True, read_only=False)
    force_filter: float = setting(0.002, "Time constant of the low-pass on the measured F_h used by the hold "
                                  "(pressure noise; SPEC 4.2a)", unit="s", range=(0.0, 10.0), open_low=True,
                                  read_only=False)
    slip_tol: float = setting(5e-7, "Displacement from the hold position that counts as a slip; effective "
                              "max(slip_tol, noise_k sigma) (SPEC 4.2a)", unit="rad or m", range=(0.0, 1.0),
                              read_only=False)
    slip_lead: float = setting(0.5, "Lead beta of the re-centred force target, fraction of F_s; 0 = "
                               "centre on the load (SPEC 4.2a)", unit="1", range=(0.0, 1.0), read_only=False)
    noise_k: float = setting(5.0, "Tolerances in units of the estimated position-noise sigma (SPEC 4.2a)",
                             unit="sigma", range=(0.0, 1e3), open_low=True, read_only=False)
    nudge_tol: float = setting(2e-6, "Hold offset |r - y| above which the hold nudges the axis towards the "
                               "target; effective max(nudge_tol, noise_k sigma); 0 disables nudging "
                               "(SPEC 4.2a)", unit="rad or m", range=(0.0, 1.0), read_only=False)
    nudge_rate: float = setting(10.0, "Ramp rate of the force target during a nudge (SPEC 4.2a)",
                                unit="F_s/s", range=(0.0, 1e6), open_low=True, read_only=False)
    nudge_max: int = setting(8, "Nudges per hold at most (and none after one that did not reduce the offset; "
                             "SPEC 4.2a)", unit="nudges", range=(0, 10_000), read_only=False)
    nudge_wait: float = setting(2.0, "Quiet time after a load-driven slip before nudging (no nudging "
                                "against a moving load; SPEC 4.2a)", unit="s", range=(0.0, 3600.0),
                                open_low=True, read_only=False)
    nudge_stop: float = setting(0.5, "A nudge's slip is arrested once it has covered this fraction of the "
                                "offset, so one nudge removes most of a large offset (SPEC 4.2a)", unit="1",
                                range=(0.0, 1.0), read_only=False)

    def validate(self, prefix: str = "standstill") -> StandstillParams:
        """Each field against its schema (type, finite, range), then exit_window >= window."""
        try:
            schema.validate(self)
        except ValueError as exc:
            raise ValueError(f"{prefix}: {exc}") from None
        if self.exit_window < self.window:
            raise ValueError(f"{prefix}: exit_window ({self.exit_window}) must be >= window ({self.window})")
        return self


class NoiseEstimator:
    """Position-noise sigma from second differences (module docstring), robust to transients.

    Tracks the running median q of |d2|, d2 = y_k - 2 y_k-1 + y_k-2, multiplicatively
    (q *= 1 + eta if |d2| > q else q /= 1 + eta): scale-free, a burst of motion shorter than the
    quiet time around it does not move it (a mean-square estimate would be fooled by the
    stick-slip at the end of a move), and with ideal sensors the exact zeros of a stuck axis
    drive it to the floor. For white noise median |d2| = 0.6745 sqrt(6) sigma.
    """

    _MEDIAN_TO_SIGMA = 1.0 / (0.6745 * math.sqrt(6.0))

    def __init__(self, eta: float = 0.02, floor: float = 1e-10):
        self.up = 1.0 + float(eta)
        self.floor = float(floor)
        self.reset()

    def reset(self) -> None:
        self.q = self.floor
        self._y1 = math.nan
        self._y2 = math.nan

    def update(self, y: float) -> None:
        if self._y2 == self._y2:          # two previous samples known
            d2 = abs(y - 2.0 * self._y1 + self._y2)
            if d2 > self.q:
                self.q *= self.up
            else:
                self.q = max(self.q / self.up, self.floor)
        self._y2, self._y1 = self._y1, y

    @property
    def sigma(self) -> float:
        return self.q * self._MEDIAN_TO_SIGMA


class StandstillSupervisor:
    """Stuck detection, hold entry/exit and the force hold of one axis (module docstring)."""

    def __init__(self, params: StandstillParams, model: AxisModel, stiction: float, ts: float):
        """``stiction``: breakaway force F_s of the friction model (0 with friction off), in the
        units of F_h (N for pitch, N m on the motor shaft for slew)."""
        self.p = params.validate()
        self.model = model
        self.ts = float(ts)
        self.stiction = float(stiction)
        pv = model.pv
        # M = m_c or n J_t
        self.mass = (pv[K.PitchModelSlot.M] if model.axis == "pitch"
                     else pv[K.ModelSlot.F_N] / pv[K.ModelSlot.F_INVJ])
        self.noise = NoiseEstimator()
        self._hist = [0.0] * (self.p.stuck_periods + 1)
        self._hi = 0
        self._a_filter = min(self.ts / self.p.force_filter, 1.0)
        self._nudge_wait = int(round(self.p.nudge_wait / self.ts))
        self._slide_max = int(round(0.05 / self.ts))
        self.reset(0.0, 0.0)

    # --- measured hydraulic force -------------------------------------------------------------
    def hydraulic_force(self, p1: float, p2: float) -> float:
        """F_h from the chamber pressures: A_1 p_1 - A_2 p_2 (N) or D_m (p_1 - p_2) (N m, motor)."""
        pv = self.model.pv
        if self.model.axis == "pitch":
            return pv[K.PitchModelSlot.A1] * p1 - pv[K.PitchModelSlot.A2] * p2
        return pv[K.SlewModelSlot.DM] * (p1 - p2)

    def reset(self, y: float, f_h: float) -> None:
        self.noise.reset()
        self._hist[:] = [y] * len(self._hist)
        self._n_hist = 1
        self.stuck = False
        self.holding = False
        self.count = 0
        self.entries = 0
        self.slips = 0
        self.y_hold = y
        self._n_hold = 0
        self.armed = False
        self.f_filt = f_h
        self.f_target = f_h
        self.nudges = 0
        self.nudging = False
        self._nudge_dir = 0.0
        self._nudge_f0 = f_h
        self._nudge_e0 = 0.0
        self._quiet = 0
        self._wait = 0
        self._sliding = 0
        self._r0 = 0.0

    # --- per-period observation ---------------------------------------------------------------
    def observe(self, y: float, f_h: float) -> bool:
        """Feed the measurement of t_k; returns the stuck flag (noise-aware, module docstring)."""
        p = self.p
        self.noise.update(y)
        h = self._hist
        self._hi = (self._hi + 1) % len(h)
        h[self._hi] = y
        if self._n_hist < len(h):
            self._n_hist += 1
        tol = max(p.stuck_tol, p.noise_k * self.noise.sigma)
        self.stuck = self._n_hist == len(h) and (max(h) - min(h)) <= tol
        self.f_filt += self._a_filter * (f_h - self.f_filt)
        return self.stuck

    def rest_position(self) -> float:
        """Best estimate of where a stuck axis stands: the mean of the last samples."""
        return sum(self._hist) / len(self._hist)

    def slip_tolerance(self) -> float:
        return max(self.p.slip_tol, self.p.noise_k * self.noise.sigma)

    # --- hold state machine -----------------------------------------------------------------------
    def update(self, ref: np.ndarray, n: int, y: float | None, v_est: float,
               still: bool | None = None) -> bool:
        """Hold decision at t_k (y None: no valid measurement this period; ``still``: ref[0..n]
        all equal, computed here when not given)."""
        p = self.p
        if not p.enabled:
            return False
        r0 = float(ref[0])
        if still is None:
            still = K.reference_status(ref, n) == 2
        if y is None:
            if self.holding and not still:
                self._leave()
            return self.holding
        if self.holding:
            # Beyond the exit window: re-track, but not in the middle of an arrested slip (the ESO
            # has not followed the jump; handing a sliding axis to the MPC overshoots) unless the
            # arrest fails: three exit windows away or not stuck again within 50 ms.
            err = abs(r0 - y)
            if not still or (err > p.exit_window and (self.armed or err > 3.0 * p.exit_window
                                                       or self._sliding > self._slide_max)):
                self._leave()
                return False
            self._track_slips(y, r0)
            if (self.armed and not self.nudging and abs(r0 - self.y_hold) > p.window
                    and (self.nudges >= p.nudge_max or self.stiction == 0.0 or p.nudge_tol == 0.0)):
                self._leave()                 # stuck outside the window, nudging cannot help: re-track
                return False
            return True
        if still and self.stuck and abs(r0 - y) < p.window and abs(v_est) < p.velocity:
            self.count += 1
            if self.count >= p.settle_periods:
                self.holding = True
                self.entries += 1
                # the load lies within F_h +- F_s: its best estimate is the force now
                self.f_target = self.f_filt
                self.nudges = 0
                self.nudging = False
                self._rearm()
        else:
            self.count = 0
        return self.holding

    def _leave(self) -> None:
        self.holding = False
        self.count = 0
        self.armed = False
        self.nudging = False

    def _rearm(self) -> None:
        self.y_hold = self.rest_position()
        self._n_hold = len(self._hist)
        self.armed = True
        self._quiet = 0
        if self._nudge_dir != 0.0:
            # a nudge has just ended in a slip: no more nudges if it did not reduce the offset
            if abs(self._r0 - self.y_hold) >= self._nudge_e0:
                self.nudges = self.p.nudge_max
            self._nudge_dir = 0.0

    def _track_slips(self, y: float, r0: float) -> None:
        self._r0 = r0
        if not self.armed:
            self._sliding += 1
            if self.stuck:
                self._rearm()
            return
        self._sliding = 0
        d = y - self.y_hold
        tol = self.slip_tolerance()
        if self.nudging and d * self._nudge_dir > 0.0:
            tol = max(tol, self.p.nudge_stop * self._nudge_e0)    # let the nudge's slip run part way
        if abs(d) > tol:
            s = 1.0 if d > 0 else -1.0
            # (2): breakaway revealed F_L = F_h - s F_s; lead beta F_s along the load's motion
            self.f_target = self.f_filt - s * (1.0 + self.p.slip_lead) * self.stiction
            self.slips += 1
            self.armed = False
            if not self.nudging:
                # a load-driven slip: fresh nudge budget, but no nudging while the load keeps moving
                self.nudges = 0
                self._wait = self._nudge_wait
            self.nudging = False
            return
        self._quiet += 1
        if self.nudging:
            # (3): ramp the force towards breakaway; the slip it causes is arrested by (2)
            self.f_target += self._nudge_dir * self.p.nudge_rate * self.stiction * self.ts
            if abs(self.f_target - self._nudge_f0) > 3.0 * self.stiction:
                # no breakaway where the model puts it: give up nudging in this hold
                self.f_target = self._nudge_f0
                self.nudging = False
                self._nudge_dir = 0.0
                self.nudges = self.p.nudge_max
            return
        # refine the hold position (mean of the samples since it stuck)
        self._n_hold = min(self._n_hold + 1, 1000)
        self.y_hold += (y - self.y_hold) / self._n_hold
        e = r0 - self.y_hold
        tol = max(self.p.nudge_tol, self.p.noise_k * self.noise.sigma)
        if (self.p.nudge_tol > 0 and self.stiction > 0 and self.nudges < self.p.nudge_max
                and self._quiet >= max(self.p.settle_periods, self._wait) and abs(e) > tol):
            self._wait = 0
            self.nudging = True
            self.nudges += 1
            self._nudge_dir = 1.0 if e > 0 else -1.0
            self._nudge_f0 = self.f_target
            self._nudge_e0 = abs(e)

    def force_rate(self, f_h: float) -> float:
        """(F* - F_h) / (M tau_F): the x3'-unit drive of the force law (1), without leakage."""
        return (self.f_target - self.f_filt) / (self.mass * self.p.force_tau)
