"""Extended state observers (SPEC 4.1; paper 3.2).

Model-assisted linear ESO (used by ESO + LTV-MPC), continuous form

    z1' = z2 + l1 e,  z2' = z3 + l2 e,
    z3' = -a1 z2 - a2 z3 + b u + w + z4 + l3 e,   z4' = l4 e,   e = y - z1,

with ``u`` the effective valve current (A), ``w`` the known terms (pressure leakage xi
and friction feedforward, x3' units) and ``z4`` the lumped disturbance in x3' units
(rad/s^3 or m/s^3). It is implemented *discretely*:

- exact zero-order-hold discretisation of the extended model (scipy.linalg.expm of the
  augmented matrix): forward Euler is unstable for the 274 rad/s hydraulic mode at 1 kHz
  (|1 + lambda Ts| > 1, SPEC 4.1);
- the error poles of the *discretised* observer, eig(Ad - Lp C), are all placed at
  exp(-w0 Ts) on the actual model (a1, a2 included) by Ackermann's formula in scaled
  coordinates x = S x~, S = diag(1, 1/Ts, 1/Ts^2, 1/Ts^3), which makes the observability
  matrix O(1)-conditioned. (The paper's gains [4w0, 6w0^2, 4w0^3, w0^4] give -w0 only for
  a pure integrator chain; on this model they leave a pole near -0.09 rad/s, SPEC 4.1.)
- current-estimator form: at t_k the prior z- is corrected with y_k,
  z = z- + Lc (y_k - z-_1), Lc = Ad^-1 Lp, and the time update z-(k+1) = Ad z + G (b u + w)
  uses the current actually sent. eig(Ad (I - Lc C)) = eig(Ad - Lp C).

For pitch a1 depends on the stroke; the discretisation and gains are precomputed on a
grid (default 1 mm) and looked up by the estimated position (deterministic, no expm per
step).

Pure-integrator ESO (ADRC, SPEC 4.4): a1 = a2 = 0, w = 0, b = b0, continuous gains
[4w, 6w^2, 4w^3, w^4] (the binomial formula); the continuous observer
z' = (A - L C) z + B b0 u + L y is discretised exactly with u and y held over the period,
so its matrix exp((A - L C) Ts) has its four eigenvalues at exp(-w Ts).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import njit

from .model import AxisModel


def _extended(a1: float, a2: float) -> np.ndarray:
    ac = np.zeros((4, 4))
    ac[0, 1] = ac[1, 2] = 1.0
    ac[2, 1], ac[2, 2], ac[2, 3] = -a1, -a2, 1.0
    return ac


def zoh_scipy(ac: np.ndarray, bc: np.ndarray, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """[Ad Bd; 0 I] = expm([Ac Bc; 0 0] Ts) with scipy (exact ZOH)."""
    n, m = ac.shape[0], bc.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = ac * ts
    big[:n, n:] = bc * ts
    e = scipy.linalg.expm(big)
    return e[:n, :n], e[:n, n:]


def ackermann_observer(ad: np.ndarray, c: np.ndarray, poles: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Observer gain Lp with eig(Ad - Lp C) = poles (Ackermann), in scaled coordinates.

    x = S x~ with S = diag(scale); Lp = S Lp~ where Lp~ = phi(A~) O~^-1 e_n and phi is the
    desired characteristic polynomial. Repeated poles are fine (scipy's place_poles refuses
    a multiplicity above rank(C) = 1).
    """
    n = ad.shape[0]
    s = np.diag(scale)
    si = np.diag(1.0 / scale)
    a = si @ ad @ s
    cc = c @ s
    obs = np.vstack([cc @ np.linalg.matrix_power(a, i) for i in range(n)])
    coeffs = np.real(np.poly(poles))            # z^n + c1 z^(n-1) + ... + cn
    phi = np.zeros((n, n))
    for k, ck in enumerate(coeffs):
        phi += ck * np.linalg.matrix_power(a, n - k)
    en = np.zeros(n)
    en[-1] = 1.0
    l_tilde = phi @ np.linalg.solve(obs, en)
    return s @ l_tilde


@njit(cache=True)
def _correct(ad_unused, lc, zp, y, z):
    e = y - zp[0]
    for i in range(4):
        z[i] = zp[i] + lc[i] * e


@njit(cache=True)
def _predict(ad, g, z, drive, zp):
    for i in range(4):
        acc = g[i] * drive
        for j in range(4):
            acc += ad[i, j] * z[j]
        zp[i] = acc


@njit(cache=True)
def grid_index(y, grid0, grid_step, grid_n):
    """Grid cell of stroke y, m, on ``grid_n`` cells from ``grid0`` every ``grid_step`` (round half to
    even, clamped; SPEC 4.1). A non-finite y takes cell 0, so a broken estimate reaches the controller's
    finite check as NaN instead of indexing out of range. One rule for the ESO and the delay
    predictor's buffered steps (drillarm_control.delay)."""
    if grid_n == 1 or not math.isfinite(y):
        return 0
    k = int(round((y - grid0) / grid_step))
    return min(max(k, 0), grid_n - 1)


_TABLES: dict[tuple, tuple[np.ndarray, ...]] = {}
"""Observer tables by their inputs (a1 per grid cell, a2, w0, Ts): a PSO run builds the same pitch
ESO for every evaluation, and its 181 cells cost ~10-600 us of scipy expm each (README, Benchmarks)."""
_TABLES_MAX = 32


def _observer_tables(a1: tuple[float, ...], a2: float, pole: float, ts: float, c: np.ndarray,
                     scale: np.ndarray) -> tuple[np.ndarray, ...]:
    """(Ad, G, Lp, Lc) per grid cell: the exact ZOH of the extended model and the Ackermann gains with
    every pole at ``pole`` (SPEC 4.1). The arrays are read-only: callers copy them."""
    m = len(a1)
    ad_t, g_t, lp_t, lc_t = np.zeros((m, 4, 4)), np.zeros((m, 4)), np.zeros((m, 4)), np.zeros((m, 4))
    e3 = np.array([[0.0], [0.0], [1.0], [0.0]])
    poles = np.full(4, pole)
    for k in range(m):
        ad, g = zoh_scipy(_extended(a1[k], a2), e3, ts)
        lp = ackermann_observer(ad, c, poles, scale)
        ad_t[k], g_t[k], lp_t[k] = ad, g[:, 0], lp
        lc_t[k] = np.linalg.solve(ad, lp)
    for t in (ad_t, g_t, lp_t, lc_t):
        t.flags.writeable = False
    return ad_t, g_t, lp_t, lc_t


class ModelESO:
    """Model-assisted discrete ESO with poles of the discretised error dynamics at exp(-w0 Ts)."""

    def __init__(self, model: AxisModel, w0: float, ts: float, grid_step: float = 1e-3):
        if not (math.isfinite(w0) and w0 > 0):
            raise ValueError(f"ESO bandwidth w0 must be a finite rate > 0 rad/s, got {w0!r}")
        if not (math.isfinite(ts) and ts > 0):
            raise ValueError(f"period must be > 0 s, got {ts!r}")
        if w0 * ts >= 1.0:
            raise ValueError(f"ESO bandwidth w0 = {w0} rad/s is too fast for Ts = {ts} s (need w0 Ts < 1)")
        self.model = model
        self.w0 = float(w0)
        self.ts = float(ts)
        self.pole = math.exp(-w0 * ts)
        c = np.array([[1.0, 0.0, 0.0, 0.0]])
        scale = np.array([1.0, 1.0 / ts, 1.0 / ts ** 2, 1.0 / ts ** 3])
        if model.axis == "pitch":
            n = int(round((model.y_max - model.y_min) / grid_step)) + 1
            self.grid = np.linspace(model.y_min, model.y_max, max(n, 2))
        else:
            self.grid = np.array([0.5 * (model.y_min + model.y_max)])
        self.grid_step = float(self.grid[1] - self.grid[0]) if self.grid.size > 1 else 1.0
        self._grid0 = float(self.grid[0])
        a1 = tuple(float(model.a1(y)) for y in self.grid)
        key = (a1, float(model.a2()), self.w0, self.ts)
        tables = _TABLES.get(key)
        if tables is None:
            tables = _observer_tables(a1, key[1], self.pole, ts, c, scale)
            if len(_TABLES) >= _TABLES_MAX:
                _TABLES.pop(next(iter(_TABLES)))
            _TABLES[key] = tables
        # copies: each ESO owns its arrays (the compiled period takes them by address)
        self._ad, self._g, self._lp, self._lc = (t.copy() for t in tables)
        self.z = np.zeros(4)
        """Corrected estimate at t_k: [position, velocity, acceleration, disturbance]."""
        self._zp = np.zeros(4)
        self._kv = np.zeros(1, dtype=np.int64)
        """Grid cell of the time update (the compiled controller period reads and sets it in place)."""

    @property
    def _k(self) -> int:
        return int(self._kv[0])

    @_k.setter
    def _k(self, k: int) -> None:
        self._kv[0] = k

    def _index(self, y: float) -> int:
        """Grid cell of stroke y (:func:`grid_index`)."""
        return grid_index(y, self._grid0, self.grid_step, self.grid.size)

    def reset(self, y: float) -> None:
        """At rest at y: z = [y, 0, 0, 0] (prior and posterior)."""
        self.z[:] = 0.0
        self.z[0] = y
        self._zp[:] = self.z
        self._k = self._index(y)

    def correct(self, y: float) -> np.ndarray:
        """Measurement update with y_k; returns z (view, do not keep)."""
        _correct(self._ad[self._k], self._lc[self._k], self._zp, float(y), self.z)
        self._k = self._index(self.z[0])
        return self.z

    def skip_correction(self) -> np.ndarray:
        """No measurement this period (dropout): z = prior."""
        self.z[:] = self._zp
        self._k = self._index(self.z[0])
        return self.z

    def predict(self, b: float, u_eff: float, w: float) -> None:
        """Time update over [t_k, t_k+Ts] with effective current u_eff (A), gain b and known w."""
        _predict(self._ad[self._k], self._g[self._k], self.z, b * u_eff + w, self._zp)

    @property
    def prior(self) -> np.ndarray:
        """Prediction for the next sample (copy)."""
        return self._zp.copy()

    def error_matrix(self, y: float | None = None) -> np.ndarray:
        """Ad - Lp C of the discretised a-priori error dynamics at stroke y (tests)."""
        k = self._index(self.z[0] if y is None else y)
        c = np.array([[1.0, 0.0, 0.0, 0.0]])
        return self._ad[k] - np.outer(self._lp[k], c[0])

    def discretisation(self, y: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(Ad, G) of the extended model at stroke y (tests)."""
        k = self._index(self.z[0] if y is None else y)
        return self._ad[k].copy(), self._g[k].copy()


class IntegratorESO:
    """Pure-integrator linear ESO of third-order ADRC with the binomial gains (SPEC 4.4).

    z' = A z + B b0 u + L (y - z1), A = shift chain, L = [4w, 6w^2, 4w^3, w^4];
    discretised exactly as the LTI system z' = (A - L C) z + [B b0, L] [u; y] with ZOH.
    Units as given to it (ADRC runs the paper's gains with u in mA).
    """

    def __init__(self, w: float, b0: float, ts: float):
        if not (math.isfinite(w) and w > 0):
            raise ValueError(f"ESO bandwidth w must be a finite rate > 0 rad/s, got {w!r}")
        if not (math.isfinite(b0) and b0 != 0):
            raise ValueError(f"ADRC b0 must be finite and non-zero, got {b0!r}")
        if not (math.isfinite(ts) and ts > 0):
            raise ValueError(f"period must be > 0 s, got {ts!r}")
        self.w, self.b0, self.ts = float(w), float(b0), float(ts)
        self.gains = np.array([4 * w, 6 * w ** 2, 4 * w ** 3, w ** 4])
        a = np.diag(np.ones(3), 1)
        c = np.array([[1.0, 0.0, 0.0, 0.0]])
        acl = a - np.outer(self.gains, c[0])
        bu = np.zeros((4, 2))
        bu[2, 0] = b0
        bu[:, 1] = self.gains
        self.phi, gam = zoh_scipy(acl, bu, ts)
        self.gam_u = np.ascontiguousarray(gam[:, 0])
        self.gam_y = np.ascontiguousarray(gam[:, 1])
        self.z = np.zeros(4)

    def reset(self, y: float) -> None:
        self.z[:] = 0.0
        self.z[0] = y

    def update(self, y: float, u: float) -> np.ndarray:
        """z(k+1) from z(k), the measurement y_k and the input u_k held over the period."""
        self.z = self.phi @ self.z + self.gam_u * u + self.gam_y * y
        return self.z
