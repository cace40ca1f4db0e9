"""Friction as a known, measurable disturbance (SPEC 3; the paper's contribution 2).

In the third-order model friction enters x3' through its time derivative (SPEC 3):

    slew:  f_fric = -(C_im/(n J_t V)) T_f(n v) - T_f'(n v) a / J_t
    pitch: f_fric = -F_f'(v) a / m_c

with the Stribeck law T_f of SPEC 2.2, sgn() regularised as tanh(w / eps) so that T_f' is
bounded (T_s / eps + k_f at w = 0) - an unregularised derivative is a Dirac pulse at
every velocity reversal and destabilises the loop (SPEC 3).

Modes (``mode``):

- ``"reference"`` (default, used by pltv_mpc): evaluate f_fric at the *reference*
  velocity and acceleration, obtained by central differences of the reference preview.
  It is smooth and known over the whole MPC horizon (it becomes the time-varying
  disturbance sequence of the prediction), and it fades to exactly zero when the
  reference stands still (tanh(0) = 0): at standstill the compensation cannot switch
  sign on the noise of an estimated velocity, which is one of the drivers of the pitch
  stick-slip hunting seen in the reference prototype (SPEC 4.2a).
- ``"state"`` (the paper's literal form): evaluate at the ESO estimates (z2, z3);
  enters the linearisation and is held over the horizon.
- ``"off"``: no friction model (pltv_mpc_nofric); the ESO alone absorbs friction, and the
  standstill hold has no breakaway force to re-centre on (``standstill.py``).

What it is worth on this plant: README, Results, "Friction compensation" (most of the gain is the
breakaway force in the standstill hold, not the feedforward along the reference).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import kernels as K
from .model import AxisModel

MODES: tuple[str, ...] = ("off", "reference", "state")


@njit(cache=True)
def reference_friction_sequence(pv, ref, r_prev, ts, n, w_clip, out):
    """f_fric at the reference velocity/acceleration for samples 0..n-1 of ``ref``.

    ``ref[i]`` is the reference at t_k + i Ts, ``r_prev`` the one at t_{k-1};
    v_i = (r_{i+1} - r_{i-1}) / (2 Ts), a_i = (r_{i+1} - 2 r_i + r_{i-1}) / Ts^2.
    The result is clipped to +-w_clip (a reference step has an unbounded difference
    quotient; the friction of an infeasible reference carries no information).
    """
    m = ref.shape[0]
    for i in range(n):
        rm = r_prev if i == 0 else ref[i - 1]
        r0 = ref[i]
        rp = ref[i + 1] if i + 1 < m else 2.0 * r0 - rm
        v = (rp - rm) / (2.0 * ts)
        a = (rp - 2.0 * r0 + rm) / (ts * ts)
        w = K.friction_accel_term(pv, v, a)
        out[i] = min(max(w, -w_clip), w_clip)
    return out


class FrictionFeedforward:
    """Known friction disturbance for the ESO and the MPC prediction (SPEC 3)."""

    def __init__(self, model: AxisModel, mode: str = "reference", clip_fraction: float = 0.25):
        if mode not in MODES:
            raise ValueError(f"friction mode must be one of {MODES}, got {mode!r}")
        if not (math.isfinite(clip_fraction) and clip_fraction > 0):
            raise ValueError(f"friction clip_fraction must be > 0, got {clip_fraction!r}")
        self.model = model
        self.mode = mode
        p1, p2 = model.p_s / 2.0, model.p_s / 2.0
        y_mid = 0.5 * (model.y_min + model.y_max)
        # clip: a fraction of what the full valve current can do, in x3' units
        self.w_clip = clip_fraction * model.b(y_mid, p1, p2, 0.0) * model.u_max

    @property
    def at_state(self) -> bool:
        """True when friction is evaluated at the ESO state inside the model (paper's form)."""
        return self.mode == "state"

    def sequence(self, ref: np.ndarray, r_prev: float, ts: float, n: int, out: np.ndarray) -> np.ndarray:
        """Known friction term f_fric for the samples k .. k+n-1 into ``out`` (x3' units).

        Zero unless mode == 'reference' (the 'state' mode evaluates inside the model).
        """
        if self.mode != "reference":
            out[:n] = 0.0
            return out
        return reference_friction_sequence(self.model.pv, ref, float(r_prev), ts, n, self.w_clip, out)
