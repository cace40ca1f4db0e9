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
from drillarm_description.slots import SlotLayout
from drillarm_msgs_py import schema
from drillarm_msgs_py.schema import setting
from numba import njit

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


_MEDIAN_TO_SIGMA = 1.0 / (0.6745 * math.sqrt(6.0))
"""sigma / median |d2| for white noise (median |d2| = 0.6745 sqrt(6) sigma)."""

NoiseSlot = SlotLayout.define("NoiseSlot", [(0, (
    ("Q", "running median of |d2|, rad or m"),
    ("Y1", "previous sample, rad or m (NaN: none yet)"),
    ("Y2", "the sample before, rad or m (NaN: none yet)"),
    ("UP", "multiplicative step 1 + eta"),
    ("FLOOR", "lower bound of Q, rad or m"),
))], module=__name__, summary="State and settings of the noise estimator (:func:`noise_update`).")


@njit(cache=True)
def noise_update(nz, y):
    """One sample y into the estimator ``nz`` (:class:`NoiseSlot`; :class:`NoiseEstimator`)."""
    if nz[NoiseSlot.Y2] == nz[NoiseSlot.Y2]:          # two previous samples known
        d2 = abs(y - 2.0 * nz[NoiseSlot.Y1] + nz[NoiseSlot.Y2])
        if d2 > nz[NoiseSlot.Q]:
            nz[NoiseSlot.Q] *= nz[NoiseSlot.UP]
        else:
            q = nz[NoiseSlot.Q] / nz[NoiseSlot.UP]
            nz[NoiseSlot.Q] = q if q >= nz[NoiseSlot.FLOOR] else nz[NoiseSlot.FLOOR]
    nz[NoiseSlot.Y2] = nz[NoiseSlot.Y1]
    nz[NoiseSlot.Y1] = y


@njit(cache=True)
def _noise_reset(nz):
    nz[NoiseSlot.Q] = nz[NoiseSlot.FLOOR]
    nz[NoiseSlot.Y1] = np.nan
    nz[NoiseSlot.Y2] = np.nan


class NoiseEstimator:
    """Position-noise sigma from second differences (module docstring), robust to transients.

    Tracks the running median q of |d2|, d2 = y_k - 2 y_k-1 + y_k-2, multiplicatively
    (q *= 1 + eta if |d2| > q else q /= 1 + eta): scale-free, a burst of motion shorter than the
    quiet time around it does not move it (a mean-square estimate would be fooled by the
    stick-slip at the end of a move), and with ideal sensors the exact zeros of a stuck axis
    drive it to the floor. For white noise median |d2| = 0.6745 sqrt(6) sigma.

    The numbers live in a :class:`NoiseSlot` vector (``state``) that the compiled supervisor
    updates in place (:func:`noise_update`); this class is its Python face.
    """

    def __init__(self, eta: float = 0.02, floor: float = 1e-10, state: np.ndarray | None = None):
        self.state = np.zeros(NoiseSlot.vector_size()) if state is None else state
        self.state[NoiseSlot.UP] = 1.0 + float(eta)
        self.state[NoiseSlot.FLOOR] = float(floor)
        self.reset()

    def reset(self) -> None:
        _noise_reset(self.state)

    def update(self, y: float) -> None:
        noise_update(self.state, float(y))

    @property
    def q(self) -> float:
        return float(self.state[NoiseSlot.Q])

    @property
    def sigma(self) -> float:
        return float(self.state[NoiseSlot.Q]) * _MEDIAN_TO_SIGMA


SupervisorSetting = SlotLayout.define("SupervisorSetting", [(0, (
    ("ENABLED", "1: supervision on"),
    ("WINDOW", "hold entry window, rad or m"),
    ("EXIT_WINDOW", "hold exit window, rad or m"),
    ("VELOCITY", "entry velocity bound, rad/s or m/s"),
    ("SETTLE", "settle_periods, periods"),
    ("STUCK_TOL", "stuck tolerance, rad or m"),
    ("NOISE_K", "tolerances in noise sigmas"),
    ("SLIP_TOL", "slip tolerance, rad or m"),
    ("SLIP_LEAD", "lead beta of the re-centred target, fraction of F_s"),
    ("NUDGE_TOL", "nudge offset threshold, rad or m (0: no nudging)"),
    ("NUDGE_RATE", "force-target ramp of a nudge, F_s/s"),
    ("NUDGE_MAX", "nudges per hold"),
    ("NUDGE_WAIT", "quiet periods after a load-driven slip before nudging"),
    ("NUDGE_STOP", "fraction of the offset a nudge's slip may cover"),
    ("STICTION", "F_s of the friction model, N or N m (0: friction off)"),
    ("TS", "control period, s"),
    ("A_FILTER", "gain of the F_h low-pass per period, min(Ts / force_filter, 1)"),
    ("SLIDE_MAX", "periods of sliding before the hold gives up, 50 ms"),
    ("MASS", "M = m_c (pitch, kg) or n J_t (slew, kg m^2 on the motor side)"),
    ("FORCE_TAU", "tau_F of the force law, s"),
    ("PITCH", "1: F_h = A_1 p_1 - A_2 p_2 (pitch); 0: F_h = D_m (p_1 - p_2) (slew)"),
    ("A1", "A_1 (pitch), m^2; D_m (slew), m^3/rad"),
    ("A2", "A_2 (pitch), m^2; unused (slew)"),
))], module=__name__, summary="Settings of the compiled supervisor (:class:`StandstillSupervisor`).")

SupervisorSlot = SlotLayout.define("SupervisorSlot", [(0, (
    ("STUCK", "1: the last n + 1 samples lie within the tolerance"),
    ("HOLDING", "1: in the hold"),
    ("COUNT", "periods the entry conditions have held"),
    ("ENTRIES", "holds entered"),
    ("SLIPS", "slips detected"),
    ("Y_HOLD", "hold position, rad or m"),
    ("N_HOLD", "samples in the hold position's mean"),
    ("ARMED", "1: stuck in the hold, slips are watched"),
    ("F_FILT", "low-passed F_h, N or N m"),
    ("F_TARGET", "force target F*, N or N m"),
    ("NUDGES", "nudges in this hold"),
    ("NUDGING", "1: a nudge ramps the target"),
    ("NUDGE_DIR", "+-1: direction of the nudge, 0: none"),
    ("NUDGE_F0", "target when the nudge began, N or N m"),
    ("NUDGE_E0", "offset |r - y_hold| when the nudge began, rad or m"),
    ("QUIET", "periods without a slip in this arming"),
    ("WAIT", "quiet periods required before a nudge"),
    ("SLIDING", "periods unarmed in the hold"),
    ("R0", "reference of the last hold period, rad or m"),
    ("HI", "index of the newest sample in the history ring"),
    ("N_HIST", "samples in the history ring"),
))], module=__name__, summary="State of the compiled supervisor (:class:`StandstillSupervisor`).")


@njit(cache=True)
def _max(a, b):
    """max(a, b) as Python's builtin gives it for two floats (the first when equal)."""
    return b if b > a else a


@njit(cache=True)
def noise_tolerance(sp, nz, tol):
    """A configured tolerance widened to the noise: max(tol, noise_k sigma) (module docstring)."""
    return _max(tol, sp[SupervisorSetting.NOISE_K] * (nz[NoiseSlot.Q] * _MEDIAN_TO_SIGMA))


@njit(cache=True)
def python_float_sum(a):
    """sum(a) of a float sequence exactly as CPython >= 3.12 computes it (Neumaier compensation)."""
    f = 0.0
    c = 0.0
    for i in range(a.size):
        x = a[i]
        t = f + x
        if abs(f) >= abs(x):
            c += (f - t) + x
        else:
            c += (x - t) + f
        f = t
    if c != 0.0 and math.isfinite(c):
        f += c
    return f


@njit(cache=True)
def hydraulic_force(sp, p1, p2):
    """F_h from the chamber pressures (module docstring): A_1 p_1 - A_2 p_2 or D_m (p_1 - p_2)."""
    if sp[SupervisorSetting.PITCH] != 0.0:
        return sp[SupervisorSetting.A1] * p1 - sp[SupervisorSetting.A2] * p2
    return sp[SupervisorSetting.A1] * (p1 - p2)


@njit(cache=True)
def supervisor_reset(st, hist, nz, y, f_h):
    """The state at rest at y with the force f_h (:meth:`StandstillSupervisor.reset`)."""
    _noise_reset(nz)
    hi = st[SupervisorSlot.HI]            # the ring keeps its position (the mean sums in ring order)
    st[:] = 0.0
    st[SupervisorSlot.HI] = hi
    hist[:] = y
    st[SupervisorSlot.N_HIST] = 1.0
    st[SupervisorSlot.Y_HOLD] = y
    st[SupervisorSlot.F_FILT] = f_h
    st[SupervisorSlot.F_TARGET] = f_h
    st[SupervisorSlot.NUDGE_F0] = f_h


@njit(cache=True)
def supervisor_observe(sp, st, hist, nz, y, f_h):
    """Feed the measurement of t_k; returns the stuck flag (noise-aware, module docstring)."""
    noise_update(nz, y)
    n = hist.size
    hi = (int(st[SupervisorSlot.HI]) + 1) % n
    st[SupervisorSlot.HI] = hi
    hist[hi] = y
    if st[SupervisorSlot.N_HIST] < n:
        st[SupervisorSlot.N_HIST] += 1.0
    tol = noise_tolerance(sp, nz, sp[SupervisorSetting.STUCK_TOL])
    lo = hist[0]
    up = hist[0]
    for i in range(1, n):
        v = hist[i]
        if v < lo:
            lo = v
        if v > up:
            up = v
    stuck = st[SupervisorSlot.N_HIST] == n and (up - lo) <= tol
    st[SupervisorSlot.STUCK] = 1.0 if stuck else 0.0
    st[SupervisorSlot.F_FILT] += sp[SupervisorSetting.A_FILTER] * (f_h - st[SupervisorSlot.F_FILT])
    return stuck


@njit(cache=True)
def rest_position(hist):
    """Best estimate of where a stuck axis stands: the mean of the last samples."""
    return python_float_sum(hist) / hist.size


@njit(cache=True)
def _leave(st):
    st[SupervisorSlot.HOLDING] = 0.0
    st[SupervisorSlot.COUNT] = 0.0
    st[SupervisorSlot.ARMED] = 0.0
    st[SupervisorSlot.NUDGING] = 0.0


@njit(cache=True)
def _rearm(sp, st, hist):
    st[SupervisorSlot.Y_HOLD] = rest_position(hist)
    st[SupervisorSlot.N_HOLD] = hist.size
    st[SupervisorSlot.ARMED] = 1.0
    st[SupervisorSlot.QUIET] = 0.0
    if st[SupervisorSlot.NUDGE_DIR] != 0.0:
        # a nudge has just ended in a slip: no more nudges if it did not reduce the offset
        if abs(st[SupervisorSlot.R0] - st[SupervisorSlot.Y_HOLD]) >= st[SupervisorSlot.NUDGE_E0]:
            st[SupervisorSlot.NUDGES] = sp[SupervisorSetting.NUDGE_MAX]
        st[SupervisorSlot.NUDGE_DIR] = 0.0


@njit(cache=True)
def _track_slips(sp, st, hist, nz, y, r0):
    st[SupervisorSlot.R0] = r0
    if st[SupervisorSlot.ARMED] == 0.0:
        st[SupervisorSlot.SLIDING] += 1.0
        if st[SupervisorSlot.STUCK] != 0.0:
            _rearm(sp, st, hist)
        return
    st[SupervisorSlot.SLIDING] = 0.0
    d = y - st[SupervisorSlot.Y_HOLD]
    tol = noise_tolerance(sp, nz, sp[SupervisorSetting.SLIP_TOL])
    stiction = sp[SupervisorSetting.STICTION]
    if st[SupervisorSlot.NUDGING] != 0.0 and d * st[SupervisorSlot.NUDGE_DIR] > 0.0:
        # let the nudge's slip run part way
        tol = _max(tol, sp[SupervisorSetting.NUDGE_STOP] * st[SupervisorSlot.NUDGE_E0])
    if abs(d) > tol:
        s = 1.0 if d > 0 else -1.0
        # (2): breakaway revealed F_L = F_h - s F_s; lead beta F_s along the load's motion
        lead = 1.0 + sp[SupervisorSetting.SLIP_LEAD]
        st[SupervisorSlot.F_TARGET] = st[SupervisorSlot.F_FILT] - s * lead * stiction
        st[SupervisorSlot.SLIPS] += 1.0
        st[SupervisorSlot.ARMED] = 0.0
        if st[SupervisorSlot.NUDGING] == 0.0:
            # a load-driven slip: fresh nudge budget, but no nudging while the load keeps moving
            st[SupervisorSlot.NUDGES] = 0.0
            st[SupervisorSlot.WAIT] = sp[SupervisorSetting.NUDGE_WAIT]
        st[SupervisorSlot.NUDGING] = 0.0
        return
    st[SupervisorSlot.QUIET] += 1.0
    if st[SupervisorSlot.NUDGING] != 0.0:
        # (3): ramp the force towards breakaway; the slip it causes is arrested by (2)
        rate = st[SupervisorSlot.NUDGE_DIR] * sp[SupervisorSetting.NUDGE_RATE]
        ramp = rate * stiction * sp[SupervisorSetting.TS]
        st[SupervisorSlot.F_TARGET] += ramp
        if abs(st[SupervisorSlot.F_TARGET] - st[SupervisorSlot.NUDGE_F0]) > 3.0 * stiction:
            # no breakaway where the model puts it: give up nudging in this hold
            st[SupervisorSlot.F_TARGET] = st[SupervisorSlot.NUDGE_F0]
            st[SupervisorSlot.NUDGING] = 0.0
            st[SupervisorSlot.NUDGE_DIR] = 0.0
            st[SupervisorSlot.NUDGES] = sp[SupervisorSetting.NUDGE_MAX]
        return
    # refine the hold position (mean of the samples since it stuck)
    n_hold = st[SupervisorSlot.N_HOLD] + 1.0
    st[SupervisorSlot.N_HOLD] = n_hold if n_hold <= 1000.0 else 1000.0
    st[SupervisorSlot.Y_HOLD] += (y - st[SupervisorSlot.Y_HOLD]) / st[SupervisorSlot.N_HOLD]
    e = r0 - st[SupervisorSlot.Y_HOLD]
    tol = noise_tolerance(sp, nz, sp[SupervisorSetting.NUDGE_TOL])
    if (sp[SupervisorSetting.NUDGE_TOL] > 0 and stiction > 0
            and st[SupervisorSlot.NUDGES] < sp[SupervisorSetting.NUDGE_MAX]
            and st[SupervisorSlot.QUIET] >= _max(sp[SupervisorSetting.SETTLE], st[SupervisorSlot.WAIT])
            and abs(e) > tol):
        st[SupervisorSlot.WAIT] = 0.0
        st[SupervisorSlot.NUDGING] = 1.0
        st[SupervisorSlot.NUDGES] += 1.0
        st[SupervisorSlot.NUDGE_DIR] = 1.0 if e > 0 else -1.0
        st[SupervisorSlot.NUDGE_F0] = st[SupervisorSlot.F_TARGET]
        st[SupervisorSlot.NUDGE_E0] = abs(e)


@njit(cache=True)
def supervisor_update(sp, st, hist, nz, r0, still, has_y, y, v_est):
    """Hold decision at t_k (``has_y`` False: no valid measurement this period; ``still``: the
    reference preview stands still); returns the holding flag (module docstring: entry, exit)."""
    if sp[SupervisorSetting.ENABLED] == 0.0:
        return False
    if not has_y:
        if st[SupervisorSlot.HOLDING] != 0.0 and not still:
            _leave(st)
        return st[SupervisorSlot.HOLDING] != 0.0
    exit_window = sp[SupervisorSetting.EXIT_WINDOW]
    window = sp[SupervisorSetting.WINDOW]
    if st[SupervisorSlot.HOLDING] != 0.0:
        # Beyond the exit window: re-track, but not in the middle of an arrested slip (the ESO
        # has not followed the jump; handing a sliding axis to the MPC overshoots) unless the
        # arrest fails: three exit windows away or not stuck again within 50 ms.
        err = abs(r0 - y)
        armed = st[SupervisorSlot.ARMED] != 0.0
        slid_long = st[SupervisorSlot.SLIDING] > sp[SupervisorSetting.SLIDE_MAX]
        if not still or (err > exit_window and (armed or err > 3.0 * exit_window or slid_long)):
            _leave(st)
            return False
        _track_slips(sp, st, hist, nz, y, r0)
        if (st[SupervisorSlot.ARMED] != 0.0 and st[SupervisorSlot.NUDGING] == 0.0
                and abs(r0 - st[SupervisorSlot.Y_HOLD]) > window
                and (st[SupervisorSlot.NUDGES] >= sp[SupervisorSetting.NUDGE_MAX]
                     or sp[SupervisorSetting.STICTION] == 0.0 or sp[SupervisorSetting.NUDGE_TOL] == 0.0)):
            _leave(st)                 # stuck outside the window, nudging cannot help: re-track
            return False
        return True
    if (still and st[SupervisorSlot.STUCK] != 0.0 and abs(r0 - y) < window
            and abs(v_est) < sp[SupervisorSetting.VELOCITY]):
        st[SupervisorSlot.COUNT] += 1.0
        if st[SupervisorSlot.COUNT] >= sp[SupervisorSetting.SETTLE]:
            st[SupervisorSlot.HOLDING] = 1.0
            st[SupervisorSlot.ENTRIES] += 1.0
            # the load lies within F_h +- F_s: its best estimate is the force now
            st[SupervisorSlot.F_TARGET] = st[SupervisorSlot.F_FILT]
            st[SupervisorSlot.NUDGES] = 0.0
            st[SupervisorSlot.NUDGING] = 0.0
            _rearm(sp, st, hist)
    else:
        st[SupervisorSlot.COUNT] = 0.0
    return st[SupervisorSlot.HOLDING] != 0.0


@njit(cache=True)
def force_rate(sp, st):
    """(F* - F_h) / (M tau_F): the x3'-unit drive of the force law (1), without leakage."""
    return (st[SupervisorSlot.F_TARGET] - st[SupervisorSlot.F_FILT]) / (sp[SupervisorSetting.MASS]
                                                                     * sp[SupervisorSetting.FORCE_TAU])


def _state_field(slot: SupervisorSlot, kind: type, doc: str) -> property:
    """A read-only view of one state slot, as ``kind``."""
    return property(lambda self: kind(self.state[slot]), doc=doc)


class StandstillSupervisor:
    """Stuck detection, hold entry/exit and the force hold of one axis (module docstring).

    Its numbers are the vectors ``settings`` (:class:`SupervisorSetting`), ``state``
    (:class:`SupervisorSlot`), ``hist`` (the last stuck_periods + 1 positions) and ``noise.state``
    (:class:`NoiseSlot`); the logic is the compiled functions above, which the controller's compiled
    period calls on the same vectors. The methods here are their Python face (tests, other paths).
    """

    stuck = _state_field(SupervisorSlot.STUCK, bool, "The last samples lie within the stuck tolerance.")
    holding = _state_field(SupervisorSlot.HOLDING, bool, "In the hold.")
    count = _state_field(SupervisorSlot.COUNT, int, "Periods the hold-entry conditions have held.")
    entries = _state_field(SupervisorSlot.ENTRIES, int, "Holds entered.")
    slips = _state_field(SupervisorSlot.SLIPS, int, "Slips detected.")
    y_hold = _state_field(SupervisorSlot.Y_HOLD, float, "Hold position, rad or m.")
    armed = _state_field(SupervisorSlot.ARMED, bool, "Stuck in the hold: slips are watched.")
    f_filt = _state_field(SupervisorSlot.F_FILT, float, "Low-passed hydraulic force F_h, N or N m.")
    f_target = _state_field(SupervisorSlot.F_TARGET, float, "Force target F*, N or N m.")
    nudges = _state_field(SupervisorSlot.NUDGES, int, "Nudges in this hold.")
    nudging = _state_field(SupervisorSlot.NUDGING, bool, "A nudge ramps the force target.")

    def __init__(self, params: StandstillParams, model: AxisModel, stiction: float, ts: float,
                 blind_periods: int = 0):
        """``stiction``: breakaway force F_s of the friction model (0 with friction off), in the
        units of F_h (N for pitch, N m on the motor shaft for slew). ``blind_periods``: the n = d + c
        periods a slip runs before the supervisor sees it (SPEC 4.5-7; 0 without a delay model)."""
        self.p = p = params.validate()
        self.model = model
        self.ts = float(ts)
        self.stiction = float(stiction)
        pv = model.pv
        pitch = model.axis == "pitch"
        # M = m_c or n J_t
        self.mass = float(pv[K.PitchModelSlot.M] if pitch else pv[K.ModelSlot.F_N] / pv[K.ModelSlot.F_INVJ])
        self.settings = SupervisorSetting.pack(
            ENABLED=float(p.enabled), WINDOW=p.window, EXIT_WINDOW=p.exit_window, VELOCITY=p.velocity,
            SETTLE=p.settle_periods, STUCK_TOL=p.stuck_tol, NOISE_K=p.noise_k, SLIP_TOL=p.slip_tol,
            SLIP_LEAD=p.slip_lead,
            NUDGE_TOL=self._nudge_tol(int(blind_periods), float(pv[K.ModelSlot.F_C])),
            NUDGE_RATE=p.nudge_rate, NUDGE_MAX=p.nudge_max,
            NUDGE_WAIT=int(round(p.nudge_wait / self.ts)), NUDGE_STOP=p.nudge_stop, STICTION=self.stiction,
            TS=self.ts, A_FILTER=min(self.ts / p.force_filter, 1.0), SLIDE_MAX=int(round(0.05 / self.ts)),
            MASS=self.mass, FORCE_TAU=p.force_tau, PITCH=float(pitch),
            A1=pv[K.PitchModelSlot.A1] if pitch else pv[K.SlewModelSlot.DM],
            A2=pv[K.PitchModelSlot.A2] if pitch else 0.0)
        self.state = np.zeros(SupervisorSlot.vector_size())
        self.hist = np.zeros(p.stuck_periods + 1)
        self.noise = NoiseEstimator()
        self.reset(0.0, 0.0)

    def _nudge_tol(self, n: int, coulomb: float) -> float:
        """nudge_tol, raised with a delay (SPEC 4.5-7): a nudge's slip runs unseen for n periods and
        covers up to s = (F_s - F_c)/(2 M) (n Ts)^2 (the Stribeck excess accelerating the axis; the
        hydraulic stiffness may end it sooner, so this nudges less than it could there), and a step s
        helps only offsets above s / 2. 0 stays 0 (no nudging)."""
        tol = self.p.nudge_tol
        if n == 0 or tol == 0.0:
            return tol
        step = 0.5 * max(self.stiction - coulomb, 0.0) / self.mass * (n * self.ts) ** 2
        return max(tol, 0.5 * step)

    def hydraulic_force(self, p1: float, p2: float) -> float:
        """F_h from the chamber pressures: A_1 p_1 - A_2 p_2 (N) or D_m (p_1 - p_2) (N m, motor)."""
        return hydraulic_force(self.settings, float(p1), float(p2))

    def reset(self, y: float, f_h: float) -> None:
        supervisor_reset(self.state, self.hist, self.noise.state, float(y), float(f_h))

    def observe(self, y: float, f_h: float) -> bool:
        """Feed the measurement of t_k; returns the stuck flag (noise-aware, module docstring)."""
        return supervisor_observe(self.settings, self.state, self.hist, self.noise.state, float(y),
                                  float(f_h))

    def rest_position(self) -> float:
        """Best estimate of where a stuck axis stands: the mean of the last samples."""
        return rest_position(self.hist)

    def update(self, ref: np.ndarray, n: int, y: float | None, v_est: float,
               still: bool | None = None) -> bool:
        """Hold decision at t_k (y None: no valid measurement this period; ``still``: ref[0..n]
        all equal, computed here when not given)."""
        if still is None:
            still = K.reference_status(ref, n) == 2
        return supervisor_update(self.settings, self.state, self.hist, self.noise.state, float(ref[0]),
                                 bool(still), y is not None, 0.0 if y is None else float(y), float(v_est))

    def force_rate(self, f_h: float) -> float:
        """(F* - F_h) / (M tau_F): the x3'-unit drive of the force law (1), without leakage."""
        return force_rate(self.settings, self.state)
