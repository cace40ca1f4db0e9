"""DAQP's C API, called through ctypes: the workspace the ``daqp`` wheel's ``Model`` would hold,
without its Python wrapper (SPEC 4.2, "QP backends").

``daqp.Model.update`` builds a typed memoryview per argument and ``Model.solve`` a result dict
and two array copies every call: ~40 us of the ~50 us a period's solve took (README,
Benchmarks). The wheel's extension module exports the C library's symbols, so the same C
functions are called here directly, in the same order and with the same arguments as
``Model.setup`` / ``Model.update(H, f, A, bupper, blower, sense)`` / ``Model.solve`` call them:

* once: ``allocate_daqp_settings`` (defaults), our settings written into them,
  ``setup_daqp_main(qp, work, &t, 0)``;
* every period: ``daqp_update_ldp(Rinv | M | v | d | sense, work, qp)`` and
  ``daqp_solve(res, work)``.

The problem struct points at the caller's numpy arrays (H, f, A, bounds, sense), so an update is
the caller refilling those arrays in place: nothing is copied or allocated per period, and the
solution lands in the caller's ``x``. Same C code on the same numbers: the solutions are those of
``daqp.Model`` bit for bit (test_qp_build).

The struct layouts below are DAQP 0.11's (``csrc/include/types.h``, ``api.h``; the version is
pinned in requirements.txt). Another daqp version is refused at import (:data:`DAQP_VERSION`),
before any struct is handed to it; the workspace struct lives in a buffer larger than declared, and
after set-up ``Workspace.check_layout`` reads back what ``setup_daqp_main`` wrote (sizes, the problem
and settings pointers).
"""
from __future__ import annotations

import ctypes
import importlib.metadata
from ctypes import POINTER, c_double, c_int, c_void_p

import llvmlite.binding as llb
import numpy as np

_P = c_void_p

DAQP_VERSION = "0.11.0"
"""The daqp wheel whose struct layouts are declared here (requirements.txt pins it)."""

# DAQP_UPDATE_* (constants.h): everything but the hierarchy, as Model.update with every array and sense
UPDATE_RINV, UPDATE_M, UPDATE_V, UPDATE_D, UPDATE_SENSE = 1, 2, 4, 8, 16
UPDATE_ALL = UPDATE_RINV | UPDATE_M | UPDATE_V | UPDATE_D | UPDATE_SENSE


class Problem(ctypes.Structure):
    """DAQPProblem: min 1/2 x'Hx + f'x, blower <= [x_0..x_ms-1; A x] <= bupper (H, A row-major)."""

    _fields_ = [("n", c_int), ("m", c_int), ("ms", c_int),
                ("H", _P), ("f", _P), ("A", _P), ("bupper", _P), ("blower", _P), ("sense", _P),
                ("break_points", _P), ("nh", c_int), ("problem_type", c_int)]


class Settings(ctypes.Structure):
    """DAQPSettings."""

    _fields_ = [("primal_tol", c_double), ("dual_tol", c_double), ("zero_tol", c_double),
                ("pivot_tol", c_double), ("progress_tol", c_double),
                ("cycle_tol", c_int), ("iter_limit", c_int), ("fval_bound", c_double),
                ("eps_prox", c_double), ("eta_prox", c_double), ("rho_soft", c_double),
                ("rel_subopt", c_double), ("abs_subopt", c_double), ("sing_tol", c_double),
                ("refactor_tol", c_double), ("time_limit", c_double), ("w_soft", c_double),
                ("eq_reduction", c_int), ("presolve", c_int)]


class Result(ctypes.Structure):
    """DAQPResult: x and lam point at caller-owned arrays."""

    _fields_ = [("x", _P), ("lam", _P), ("fval", c_double), ("soft_slack", c_double),
                ("exitflag", c_int), ("iter", c_int), ("nodes", c_int),
                ("solve_time", c_double), ("setup_time", c_double)]


class _Workspace(ctypes.Structure):
    """DAQPWorkspace; only n, m, ms (layout check) and settings are touched from Python."""

    _fields_ = [("qp", _P), ("n", c_int), ("m", c_int), ("ms", c_int),
                ("M", _P), ("dupper", _P), ("dlower", _P), ("Rinv", _P), ("v", _P), ("sense", _P),
                ("scaling", _P), ("RinvD", _P), ("x", _P), ("xold", _P), ("lam", _P), ("lam_star", _P),
                ("u", _P), ("fval", c_double), ("L", _P), ("D", _P), ("xldl", _P), ("zldl", _P),
                ("reuse_ind", c_int), ("WS", _P), ("n_active", c_int), ("iterations", c_int),
                ("sing_ind", c_int), ("prox_mask", _P), ("n_prox", c_int), ("soft_slack", c_double),
                ("settings", POINTER(Settings)), ("bnb", _P), ("outer_iter", c_int), ("hierarchy", _P),
                ("avi", _P), ("eq", _P), ("timer", _P), ("Mu", _P),
                ("rho_ls", _P), ("rho_us", _P), ("w_ls", _P), ("w_us", _P), ("state", c_int)]


_LIB: ctypes.CDLL | None = None


def library() -> ctypes.CDLL:
    """The C library inside the ``daqp`` extension module, with the prototypes used here."""
    global _LIB
    if _LIB is None:
        found = importlib.metadata.version("daqp")
        if found != DAQP_VERSION:
            raise ImportError(f"drillarm_control.daqp_c declares the C structs of daqp {DAQP_VERSION}, "
                              f"found daqp {found}: install the pinned version (requirements.txt)")
        import daqp
        lib = ctypes.CDLL(daqp.__file__)
        lib.allocate_daqp_settings.argtypes = [_P]
        lib.allocate_daqp_settings.restype = None
        lib.setup_daqp_main.argtypes = [_P, _P, POINTER(c_double), c_int]
        lib.setup_daqp_main.restype = c_int
        lib.daqp_update_ldp.argtypes = [c_int, _P, _P]
        lib.daqp_update_ldp.restype = c_int
        lib.daqp_solve.argtypes = [_P, _P]
        lib.daqp_solve.restype = None
        lib.free_daqp_workspace.argtypes = [_P]
        lib.free_daqp_workspace.restype = None
        lib.free_daqp_ldp.argtypes = [_P]
        lib.free_daqp_ldp.restype = None
        _LIB = lib
    return _LIB


def _register_symbols() -> None:
    """Make the two per-period C functions callable from numba-compiled code by name (their
    ``types.ExternalFunction`` declarations are in the module of the kernel that calls them,
    qp_backends). The compiled code references the symbols, not an address, so numba's on-disk
    cache stays valid across processes (each process registers the addresses of its own load)."""
    lib = library()
    for name in ("daqp_update_ldp", "daqp_solve"):
        llb.add_symbol(name, ctypes.cast(getattr(lib, name), c_void_p).value)


_register_symbols()

RES_EXITFLAG_I32 = Result.exitflag.offset // 4
"""Index of DAQPResult.exitflag (and the next one, .iter) in the result struct read as int32."""
RES_ITER_I32 = Result.iter.offset // 4
RES_SOLVE_TIME_F64 = Result.solve_time.offset // 8
"""Index of DAQPResult.solve_time in the result struct read as float64."""


def _addr(a: np.ndarray) -> int:
    if not a.flags.c_contiguous:
        raise ValueError("DAQP arrays must be C-contiguous")
    return a.ctypes.data


class Workspace:
    """One DAQP problem of fixed size over caller-owned arrays, set up once, solved every period.

    h (n, n), f (n), a (m - ms, n): float64 C-contiguous; bu, bl (m): float64; sense (m): int32;
    x (n): the solution is written here. The arrays must outlive the workspace and stay the same
    objects (their addresses are in the problem struct); refill them in place.
    """

    def __init__(self, h, f, a, bu, bl, sense, x, settings: dict) -> None:
        n, m = h.shape[0], bu.size
        ms = m - a.shape[0]
        if sense.dtype != np.int32 or any(v.dtype != np.float64 for v in (h, f, a, bu, bl, x)):
            raise TypeError("DAQP arrays: float64, sense int32")
        self._arrays = (h, f, a, bu, bl, sense, x)       # kept alive: the structs point into them
        self._lib = library()
        self.n, self.m, self.ms = n, m, ms
        if (h.shape != (n, n) or f.shape != (n,) or a.ndim != 2 or a.shape[1] != n or bl.shape != (m,)
                or sense.shape != (m,) or x.shape != (n,) or ms < 0):
            raise ValueError(f"DAQP arrays of inconsistent shapes: H {h.shape}, f {f.shape}, A {a.shape}, "
                             f"bupper {bu.shape}, blower {bl.shape}, sense {sense.shape}, x {x.shape}")
        self._lam = np.zeros(m)
        self._qp = Problem(n, m, ms, _addr(h), _addr(f), _addr(a), _addr(bu), _addr(bl), _addr(sense),
                           None, 0, 0)
        # zeroed like Model's calloc, in a buffer 4x the declared struct: a layout that is larger than
        # declared (a different DAQP build) cannot write beyond it before check_layout refuses it
        self._work_buf = (ctypes.c_char * (4 * ctypes.sizeof(_Workspace)))()
        self._work = _Workspace.from_buffer(self._work_buf)
        self._res = Result(_addr(x), _addr(self._lam), 0.0, 0.0, 0, 0, 0, 0.0, 0.0)
        self._settings = settings
        self._p_qp = ctypes.addressof(self._qp)
        self._p_work = ctypes.addressof(self._work)
        self._p_res = ctypes.addressof(self._res)
        self._ready = False
        self._update = self._lib.daqp_update_ldp
        self._solve = self._lib.daqp_solve
        self.p_work, self.p_qp, self.p_res = self._p_work, self._p_qp, self._p_res
        """Addresses of the workspace, problem and result structs (for compiled callers)."""
        self.res_i32 = np.frombuffer(self._res, dtype=np.int32)
        self.res_f64 = np.frombuffer(self._res, dtype=np.float64)
        """The result struct as int32 / float64 arrays (views that keep it alive)."""

    def _apply_settings(self) -> None:
        s = self._work.settings.contents
        for k, v in self._settings.items():
            if not hasattr(s, k):
                raise KeyError(f"unknown DAQP setting {k!r}")
            setattr(s, k, v)

    def check_layout(self) -> None:
        """Refuse a DAQP whose workspace layout is not the one declared here (after setup)."""
        w = self._work
        if (w.n, w.m, w.ms) != (self.n, self.m, self.ms) or w.qp != self._p_qp or not w.settings:
            raise RuntimeError(f"DAQP workspace layout mismatch (read n, m, ms = {w.n}, {w.m}, {w.ms}; "
                               f"expected {self.n}, {self.m}, {self.ms}): not the pinned daqp 0.11")

    def setup(self) -> int:
        """Set up the LDP from the arrays' current numbers; DAQP's flag (< 0: failed)."""
        lib = self._lib
        self.close()                                      # a second set-up must not leak the first
        lib.allocate_daqp_settings(self._p_work)
        if not self._work.settings:
            raise MemoryError("DAQP could not allocate its settings")
        self._apply_settings()
        t = c_double(0.0)
        flag = lib.setup_daqp_main(self._p_qp, self._p_work, ctypes.byref(t), 0)
        if flag < 0:
            # on failure setup_daqp_main drops the settings pointer (settings it did not allocate are
            # not freed: 136 bytes, as with daqp.Model); the next set-up allocates them again
            return int(flag)
        self._ready = True
        try:
            self.check_layout()
        except RuntimeError:
            self.close()
            raise
        return int(flag)

    @property
    def ready(self) -> bool:
        return self._ready

    def update(self) -> int:
        """Refresh the LDP from the arrays' current numbers (H, A, f, bounds, sense)."""
        return self._update(UPDATE_ALL, self._p_work, self._p_qp)

    def solve(self) -> Result:
        """Solve; x is written into the caller's array. The Result struct is reused (read it now)."""
        self._solve(self._p_res, self._p_work)
        return self._res

    def close(self) -> None:
        if self._ready:
            self._lib.free_daqp_workspace(self._p_work)
            self._lib.free_daqp_ldp(self._p_work)
            self._ready = False

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:   # interpreter shutdown: the library may be gone already
            pass
