"""ESO + LTV-MPC with friction feedforward and dead-zone compensation (SPEC 4.1, 4.2).

One period (``step``), with the measurement of t_k and the reference preview:

1. ESO measurement update with y_k (dropout: the prior is used, counted);
2. standstill supervision (:mod:`standstill`): noise-aware stuck detection - while stuck
   the ESO is reset to rest at the measured position, so its disturbance state does not
   integrate the force the stuck friction absorbs (SPEC 4.2a) - and the hold decision;
3. known terms: pitch leakage xi(p1, p2) from the measured pressures, friction
   feedforward along the reference preview (:mod:`friction_ff`);
4. tracking: LTV-MPC increment du_0 (:mod:`ltv_mpc`), u = u(k-1) + du_0 (effective
   current); hold: the force law of :mod:`standstill` (hydraulic force from the measured
   pressures to its target; slips re-centre the target with the friction model's F_s)
   instead of the QP;
5. dead-zone compensation i = u + u_c(u) (:mod:`deadzone`), clamp to +-u_max and to
   |i - i(k-1)| <= du_max (so the *commanded* current respects the SPEC 4.2 rate too);
6. ESO time update with the effective current the valve really gives for i.

Delay (SPEC 4.5, :mod:`delay`): with ``delay.measurement_periods`` d and ``command_periods`` c
(compensation on, d + c > 0) the ESO runs d periods in the past and step 1 returns its
estimate predicted forward to t_(k+c) with the controller's own buffered drives (Smith
predictor in state space); the MPC and the known terms use that prediction, and the force
hold adds the force change the buffered commands make over the delay to the measured force.
With d + c = 0 (the default) nothing of this runs and the step is today's, bit for bit.

The step is a deterministic function of its inputs (wall-clock time only lands in the
diagnostics), so the ROS lockstep graph reproduces :func:`simulate.simulate` bit for bit.

Two forms of the same period. With no delay and the DAQP backend set up, :meth:`EsoMpcController.step`
runs the period as one compiled call (:func:`eso_mpc_period`). Otherwise it runs the Python step
below it: a delay model, OSQP, a ``qp_hook``, and the first period, which sets DAQP up. Both call the
same kernels in the same order and give the same numbers bit for bit (test_compiled_period).
"""
from __future__ import annotations

import math
import time

import numpy as np
from drillarm_description.slots import SlotLayout
from drillarm_msgs_py.diagnostics import ControllerStatus
from numba import njit

from . import array_table as AT
from . import kernels as K
from .base import check_reference_status, finite_measurement
from .deadzone import DeadZoneCompensator, dz_command, dz_effective, dz_inverse
from .delay import DelayCompensatedESO, DelayParams, DriveHistory
from .eso import ModelESO, _correct, _predict, grid_index
from .friction_ff import FrictionFeedforward, reference_friction_sequence
from .ltv_mpc import LTVMPC, OUT_FALLBACK, PLAN_LEFT, mpc_period
from .model import AxisModel
from .standstill import (
    StandstillParams,
    StandstillSupervisor,
    SupervisorSetting,
    force_rate,
    hydraulic_force,
    rest_position,
    supervisor_observe,
    supervisor_update,
)
from .step_record import STATUS_BY_CODE, EsoMpcDiagnostics, PeriodOut, QpKind

__all__ = ["EsoMpcController", "StandstillParams"]

FIN_I, FIN_U, FIN_U_EFF, FIN_B, FIN_W_FRIC = 0, 1, 2, 3, 4
FIN_SIZE = 5
"""Slots of the ``out`` vector of :func:`finish_period`."""


@njit(cache=True)
def finish_period(pv, dz_mode, u_dz, width, u_des, i_prev, du_max, u_max, y_est, pm1, pm2, w_first,
                  at_state, z, predict, ad, g, k, zp, out):
    """Steps 5-6 of the period in one compiled call (module docstring): the valve command for the
    effective current ``u_des`` (dead-zone compensation, then |i - i(k-1)| <= du_max and |i| <= u_max;
    a non-finite i becomes 0 A), the effective current it gives, and (``predict``) the ESO time
    update with it. Fills ``out`` (:data:`FIN_I` ...): i, the u whose command is i, u_eff, the model
    gain b and the state friction term."""
    i = dz_command(dz_mode, u_dz, width, u_des)
    lo, hi = i_prev - du_max, i_prev + du_max
    i = lo if i < lo else hi if i > hi else i
    i = -u_max if i < -u_max else u_max if i > u_max else i
    if not math.isfinite(i):                  # never reached in practice: NaN never reaches the valve
        i = 0.0
    u_eff = dz_effective(u_dz, i)
    b = K.model_b(pv, y_est, pm1, pm2, u_eff)
    w0 = K.model_xi(pv, y_est, pm1, pm2) + w_first
    w_fric = 0.0
    if at_state:
        w_fric = K.friction_accel_term(pv, z[1], z[2])
        w0 += w_fric
    if predict:
        _predict(ad[k], g[k], z, b * u_eff + w0, zp)
    out[FIN_I] = i
    out[FIN_U] = dz_inverse(dz_mode, u_dz, width, i)
    out[FIN_U_EFF] = u_eff
    out[FIN_B] = b
    out[FIN_W_FRIC] = w_fric


CtrlSlot = SlotLayout.define("CtrlSlot", [(0, (
    ("P1", "last finite chamber pressure p_1, Pa"),
    ("P2", "last finite chamber pressure p_2, Pa"),
    ("U", "effective current of the last period (the MPC's u(k-1)), A"),
    ("I", "commanded current of the last period, A"),
    ("U_EFF", "the valve's effective current of the last command (held periods), A"),
    ("W_FIRST", "its friction feedforward term w_1 (held periods), x3' units"),
    ("R_PREV", "reference of the last period, rad or m; NaN: none"),
    ("DROPOUTS", "non-finite measurements so far"),
    ("IN_ROW", "non-finite measurements in a row"),
    ("STEPS", "steps that commanded the valve since the reset"),
    ("WAS_HOLDING", "1: the last step was in the hold"),
))], module=__name__, summary="State of :class:`EsoMpcController` (Python attributes and the compiled period "
                              "share it).")

PeriodSetting = SlotLayout.define("PeriodSetting", [(0, (
    ("N", "reference preview N_p, samples"),
    ("TS", "control period, s"),
    ("MAX_DROPOUTS", "dropouts in a row before the valve is closed"),
    ("STUCK_RESET", "1: reset the ESO to rest while stuck"),
    ("FORCE_HOLD", "1: the force law holds (0: the MPC regulates to where the axis stands)"),
    ("FRIC_REF", "1: friction feedforward along the reference (mode 'reference')"),
    ("AT_STATE", "1: friction at the ESO state (mode 'state')"),
    ("W_CLIP", "clip of the friction feedforward, x3' units"),
    ("DZ_MODE", "dead-zone compensation mode code"),
    ("U_DZ", "valve dead zone, A"),
    ("DZ_WIDTH", "dead-zone compensation width, A"),
    ("DU_MAX", "command rate limit per period, A"),
    ("U_MAX", "command limit, A"),
    ("GRID0", "first stroke of the ESO grid, m (slew: its one cell)"),
    ("GRID_STEP", "ESO grid step, m"),
    ("GRID_N", "ESO grid cells"),
))], module=__name__, summary="Settings of :func:`eso_mpc_period`.")

_QP_HOLD, _QP_COMPILED = float(QpKind.HOLD), float(QpKind.COMPILED)
"""PeriodOut QP codes the compiled period writes (numba takes them as constants)."""
# The slots _step_compiled reads every period, as plain ints (indexing an array by an enum member
# goes through __index__ and is several times slower than by an int).
_OUT_REF_OK, _OUT_LOST, _OUT_QP = int(PeriodOut.REF_OK), int(PeriodOut.LOST), int(PeriodOut.QP)
_F64 = np.dtype(np.float64)


@njit(cache=True)
def eso_mpc_period(cs, ps, position, p1, p2, ref, pv, ad, g, lc, zp, z, kv, sp, st, hist, nz,
                   w, w_zero, ref_eff, x0, fin, cfg, work, n_fin, l_off, m_rows, o_px, o_q, o_ax, o_yfree,
                   o_srsp, p_rows, p_ptr, a_rows, a_ptr, h, ag, f, bu, bl, sense, xs, x, addrs, res_i32,
                   res_f64, plan, ist, mpc_du_max, mpc_u_max, mout, out):
    """Steps 1-6 of :meth:`EsoMpcController.step` (module docstring) in one compiled call, for no delay
    and the DAQP backend set up (``ps``: :class:`PeriodSetting`; ``cs``: :class:`CtrlSlot`, updated;
    the ESO's, the supervisor's and the MPC's vectors in place; ``out``: :class:`PeriodOut`). The same
    arithmetic in the same order as the Python step, so both give the same numbers bit for bit
    (test_compiled_period). Returns the valve command, A (0 and LOST when the estimate is lost)."""
    n = int(ps[PeriodSetting.N])
    rs = K.reference_status(ref, n)
    out[PeriodOut.REF_OK] = 1.0 if rs != 0 else 0.0
    if rs == 0:
        return 0.0                     # refused before any state is touched (the caller raises)
    still = rs == 2
    ok = math.isfinite(position) and math.isfinite(p1) and math.isfinite(p2)
    k = kv[0]
    grid0, gstep, gn = ps[PeriodSetting.GRID0], ps[PeriodSetting.GRID_STEP], int(ps[PeriodSetting.GRID_N])
    y = 0.0
    if ok:
        y = position
        cs[CtrlSlot.P1] = p1
        cs[CtrlSlot.P2] = p2
        _correct(ad[k], lc[k], zp, y, z)
        cs[CtrlSlot.IN_ROW] = 0.0
        status = 0
    else:
        for j in range(4):
            z[j] = zp[j]
        cs[CtrlSlot.DROPOUTS] += 1.0
        cs[CtrlSlot.IN_ROW] += 1.0
        status = 1
    k = grid_index(z[0], grid0, gstep, gn)
    kv[0] = k
    pm1, pm2 = cs[CtrlSlot.P1], cs[CtrlSlot.P2]
    f_h = hydraulic_force(sp, pm1, pm2)
    stuck = False
    if ok and sp[SupervisorSetting.ENABLED] != 0.0:
        stuck = supervisor_observe(sp, st, hist, nz, y, f_h)
        if stuck and ps[PeriodSetting.STUCK_RESET] != 0.0:
            z[0], z[1], z[2] = rest_position(hist), 0.0, 0.0
            z[3] = K.stuck_disturbance(pv, pm1, pm2)
    out[PeriodOut.STATUS] = status
    out[PeriodOut.STUCK] = 1.0 if stuck else 0.0
    if cs[CtrlSlot.IN_ROW] > ps[PeriodSetting.MAX_DROPOUTS] or not (
            math.isfinite(z[0]) and math.isfinite(z[1]) and math.isfinite(z[2]) and math.isfinite(z[3])):
        out[PeriodOut.LOST] = 1.0
        return 0.0
    out[PeriodOut.LOST] = 0.0
    r_prev = cs[CtrlSlot.R_PREV]
    if r_prev != r_prev:
        r_prev = 2.0 * ref[0] - ref[1]
    ts = ps[PeriodSetting.TS]
    if ps[PeriodSetting.FRIC_REF] != 0.0:
        reference_friction_sequence(pv, ref, r_prev, ts, n, ps[PeriodSetting.W_CLIP], w)
    else:
        for j in range(n):
            w[j] = 0.0
    cs[CtrlSlot.R_PREV] = ref[0]
    y_est = z[0]
    holding = supervisor_update(sp, st, hist, nz, ref[0], still, ok, y, z[1])
    if holding and cs[CtrlSlot.WAS_HOLDING] == 0.0:
        for j in range(plan.size):                # a stale plan must not be shifted in later
            plan[j] = 0.0
        ist[PLAN_LEFT] = 0
    cs[CtrlSlot.WAS_HOLDING] = 1.0 if holding else 0.0
    w_seq = w
    qp = False
    if holding and ps[PeriodSetting.FORCE_HOLD] != 0.0:
        w_s = K.model_xi(pv, y_est, pm1, pm2) + K.stuck_disturbance(pv, pm1, pm2)
        rate = force_rate(sp, st) - w_s
        b = K.model_b(pv, y_est, pm1, pm2, rate)
        u_des = rate / b if b > 0.0 else 0.0
        w_seq = w_zero
    else:
        ref_e = ref
        if holding:
            z[3] = K.stuck_disturbance(pv, pm1, pm2)
            for j in range(ref_eff.size):
                ref_eff[j] = y_est
            ref_e = ref_eff
            w_seq = w_zero
        x0[0], x0[1], x0[2] = z[0], z[1], z[2]
        u_prev = cs[CtrlSlot.U]
        du = mpc_period(pv, cfg, x0, z[3], u_prev, pm1, pm2, w_seq, ref_e, work, n_fin, l_off, m_rows, o_px,
                        o_q, o_ax, o_yfree, o_srsp, p_rows, p_ptr, a_rows, a_ptr, h, ag, f, bu, bl, sense, xs,
                        x, addrs, res_i32, res_f64, plan, ist, mpc_du_max, mpc_u_max, mout)
        u_des = u_prev + du
        qp = True
        if mout[OUT_FALLBACK] != 0.0 and status == 0:
            out[PeriodOut.STATUS] = 2
    finish_period(pv, int(ps[PeriodSetting.DZ_MODE]), ps[PeriodSetting.U_DZ], ps[PeriodSetting.DZ_WIDTH],
                  u_des, cs[CtrlSlot.I], ps[PeriodSetting.DU_MAX], ps[PeriodSetting.U_MAX], y_est, pm1, pm2,
                  w_seq[0], ps[PeriodSetting.AT_STATE] != 0.0, z, True, ad, g, k, zp, fin)
    i = fin[FIN_I]
    cs[CtrlSlot.I] = i
    cs[CtrlSlot.U] = fin[FIN_U]
    cs[CtrlSlot.U_EFF] = fin[FIN_U_EFF]
    cs[CtrlSlot.W_FIRST] = w_seq[0]
    cs[CtrlSlot.STEPS] += 1.0
    out[PeriodOut.I] = i
    out[PeriodOut.HOLDING] = 1.0 if holding else 0.0
    out[PeriodOut.QP] = _QP_COMPILED if qp else _QP_HOLD
    for j in range(4):                                  # the estimate this step used (the record's z)
        out[PeriodOut.Z1 + j] = z[j]
    return i


PERIOD_ARRAY_KINDS: tuple[tuple, ...] = (
    AT.F64_1_RO, AT.F64_3, AT.F64_2, AT.F64_2, AT.F64_1, AT.F64_1, AT.I64_1,       # pv, ESO ad g lc zp z kv
    AT.F64_1, AT.F64_1, AT.F64_1, AT.F64_1,                                        # supervisor sp st hist nz
    AT.F64_1, AT.F64_1, AT.F64_1, AT.F64_1, AT.F64_1, AT.F64_1, AT.F64_1,  # w w_zero ref_eff x0 fin cfg work
    AT.I64_1, AT.I64_1, AT.I64_1, AT.I64_1,                                        # p_rows p_ptr a_rows a_ptr
    AT.F64_2, AT.F64_2, AT.F64_1, AT.F64_1, AT.F64_1, AT.I32_1, AT.F64_1, AT.F64_1,  # h ag f bu bl sense xs x
    AT.I64_1, AT.I32_1, AT.F64_1, AT.F64_1, AT.I64_1, AT.F64_1)                    # addrs res plan ist mout
"""The arrays among :func:`eso_mpc_period`'s arguments after ``ref``, in order (its integer offsets
and the MPC's two limits go in a float vector): the slots of :func:`eso_mpc_period_table`."""
_SCALARS = slice(18, 26), slice(43, 45)
"""Where the scalars sit among those arguments (n_fin .. o_srsp; mpc_du_max, mpc_u_max)."""


@njit(cache=True)
def eso_mpc_period_table(cs, ps, position, p1, p2, ref, tab, sc, out):
    """:func:`eso_mpc_period` with its arrays as one :class:`array_table.ArrayTable` (``tab``, slots
    :data:`PERIOD_ARRAY_KINDS`) and its scalars in ``sc``: a call from Python unboxes 9 arguments
    instead of 53 (~3 us less, README, Benchmarks). The same period, bit for bit."""
    return eso_mpc_period(
        cs, ps, position, p1, p2, ref,
        AT.view_f64_1(tab, 0), AT.view_f64_3(tab, 1), AT.view_f64_2(tab, 2), AT.view_f64_2(tab, 3),
        AT.view_f64_1(tab, 4), AT.view_f64_1(tab, 5), AT.view_i64_1(tab, 6),
        AT.view_f64_1(tab, 7), AT.view_f64_1(tab, 8), AT.view_f64_1(tab, 9), AT.view_f64_1(tab, 10),
        AT.view_f64_1(tab, 11), AT.view_f64_1(tab, 12), AT.view_f64_1(tab, 13), AT.view_f64_1(tab, 14),
        AT.view_f64_1(tab, 15), AT.view_f64_1(tab, 16), AT.view_f64_1(tab, 17),
        int(sc[0]), int(sc[1]), int(sc[2]), int(sc[3]), int(sc[4]), int(sc[5]), int(sc[6]), int(sc[7]),
        AT.view_i64_1(tab, 18), AT.view_i64_1(tab, 19), AT.view_i64_1(tab, 20), AT.view_i64_1(tab, 21),
        AT.view_f64_2(tab, 22), AT.view_f64_2(tab, 23), AT.view_f64_1(tab, 24), AT.view_f64_1(tab, 25),
        AT.view_f64_1(tab, 26), AT.view_i32_1(tab, 27), AT.view_f64_1(tab, 28), AT.view_f64_1(tab, 29),
        AT.view_i64_1(tab, 30), AT.view_i32_1(tab, 31), AT.view_f64_1(tab, 32), AT.view_f64_1(tab, 33),
        AT.view_i64_1(tab, 34), sc[8], sc[9], AT.view_f64_1(tab, 35), out)


def pack_period_args(args: tuple) -> tuple[AT.ArrayTable, np.ndarray]:
    """:func:`eso_mpc_period`'s arguments after ``ref`` (and before ``out``) as the table and the
    scalar vector of :func:`eso_mpc_period_table`."""
    ints, lims = _SCALARS
    scalars = (*args[ints], *args[lims])
    arrays = args[:ints.start] + args[ints.stop:lims.start] + args[lims.stop:]
    if any(isinstance(a, np.ndarray) for a in scalars) or not all(isinstance(a, np.ndarray) for a in arrays):
        raise TypeError("eso_mpc_period's arguments are not where PERIOD_ARRAY_KINDS puts them")
    return AT.ArrayTable(arrays, PERIOD_ARRAY_KINDS), np.array(scalars, dtype=np.float64)


def _ctrl_field(slot: CtrlSlot, kind: type, doc: str) -> property:
    """One slot of the controller's state vector as an attribute of type ``kind``."""
    def get(self):
        return kind(self._cs[slot])

    def put(self, v) -> None:
        self._cs[slot] = v
    return property(get, put, doc=doc)


class EsoMpcController:
    """ESO + LTV-MPC (+ friction feedforward, dead-zone compensation, standstill force hold)."""

    _p1 = _ctrl_field(CtrlSlot.P1, float, "Last finite chamber pressure p_1, Pa.")
    _p2 = _ctrl_field(CtrlSlot.P2, float, "Last finite chamber pressure p_2, Pa.")
    u = _ctrl_field(CtrlSlot.U, float, "Effective current of the last period, A.")
    i = _ctrl_field(CtrlSlot.I, float, "Commanded current of the last period, A.")
    _u_eff = _ctrl_field(CtrlSlot.U_EFF, float, "The valve's effective current of the last command, A.")
    _w_first = _ctrl_field(CtrlSlot.W_FIRST, float, "Its friction feedforward term w_1, x3' units.")
    dropouts = _ctrl_field(CtrlSlot.DROPOUTS, int, "Non-finite measurements so far.")
    dropouts_in_row = _ctrl_field(CtrlSlot.IN_ROW, int, "Non-finite measurements in a row.")
    steps = _ctrl_field(CtrlSlot.STEPS, int, "Steps that commanded the valve since the reset.")
    _was_holding = _ctrl_field(CtrlSlot.WAS_HOLDING, bool, "The last step was in the hold.")

    @property
    def r_prev(self) -> float | None:
        """Reference of the last period, rad or m (None: none since the reset or a held gap)."""
        r = float(self._cs[CtrlSlot.R_PREV])
        return None if math.isnan(r) else r

    @r_prev.setter
    def r_prev(self, r: float | None) -> None:
        self._cs[CtrlSlot.R_PREV] = math.nan if r is None else r

    def __init__(self, model: AxisModel, eso: ModelESO, mpc: LTVMPC, friction: FrictionFeedforward,
                 deadzone: DeadZoneCompensator, standstill: StandstillParams, ts: float,
                 max_dropouts: int = 50, delay: DelayParams | None = None):
        self._cs = np.zeros(CtrlSlot.vector_size())
        self.delay = (delay or DelayParams()).validate()
        self._n_delay = self.delay.periods
        if self._n_delay > 0:
            eso = DelayCompensatedESO(eso, self.delay.measurement_periods, self.delay.command_periods)
        # force-rate drives b u + w_s of the last d + c periods (force-hold predictor, SPEC 4.5)
        self._force_drives = DriveHistory(self._n_delay)
        self.model, self.eso, self.mpc, self.friction, self.dz = model, eso, mpc, friction, deadzone
        self.ts = float(ts)
        self.preview = mpc.params.Np
        self.sp = standstill
        # the hold re-centres on slips with the friction model's breakaway force (0 when off)
        stiction = float(model.pv[K.ModelSlot.F_S]) if friction.mode != "off" else 0.0
        self.supervisor = StandstillSupervisor(standstill, model, stiction, ts, blind_periods=self._n_delay)
        if self._n_delay > 0:
            eso.stiction_band = self.delay.stuck_band * stiction / self.supervisor.mass   # F_s / M, x3 units
        self.max_dropouts = int(max_dropouts)
        self.du_max = mpc.params.du_max
        self.u_max = model.u_max
        self._w = np.zeros(self.preview)
        self._w_zero = np.zeros(self.preview)
        self._ref_eff = np.zeros(self.preview + 1)
        self._x0 = np.zeros(3)
        self._fin = np.zeros(FIN_SIZE)
        # the ESO's time-update tables (Ad, G per stroke) and its prior, for finish_period; with a
        # delay the compensating ESO predicts itself (push_command), and these are placeholders
        base_eso = eso if self._n_delay == 0 else None
        self._eso_tables = ((base_eso._ad, base_eso._g, base_eso._zp) if base_eso is not None
                            else (np.zeros((1, 4, 4)), np.zeros((1, 4)), np.zeros(4)))
        self._ps = PeriodSetting.pack(
            N=self.preview, TS=self.ts, MAX_DROPOUTS=self.max_dropouts,
            STUCK_RESET=float(standstill.stuck_reset), FORCE_HOLD=float(standstill.force_hold),
            FRIC_REF=float(friction.mode == "reference"), AT_STATE=float(friction.at_state),
            W_CLIP=friction.w_clip, DZ_MODE=deadzone.code, U_DZ=deadzone.u_dz, DZ_WIDTH=deadzone.width,
            DU_MAX=self.du_max, U_MAX=self.u_max,
            GRID0=float(eso.grid[0]) if base_eso is not None else 0.0,
            GRID_STEP=eso.grid_step if base_eso is not None else 1.0,
            GRID_N=eso.grid.size if base_eso is not None else 1)
        self._pout = np.zeros(PeriodOut.vector_size())
        self.diagnostics = EsoMpcDiagnostics(self._pout, mpc._out, self._cs, mpc._ist, self._w,
                                             self.supervisor, CtrlSlot.U, CtrlSlot.DROPOUTS)
        """The last step's record (:mod:`step_record`: read from the vectors the step writes)."""
        self._period_args: tuple | None = None
        self.compiled_period = True
        """Run each period as one compiled call where that path exists (:func:`eso_mpc_period`: no delay,
        the DAQP backend set up, no ``qp_hook``); False: always the Python step (the tests compare them)."""
        self.reset(0.5 * (model.y_min + model.y_max), model.p_s / 2, model.p_s / 2)

    def reset(self, position: float, p1: float, p2: float) -> None:
        self.eso.reset(float(position))
        self._force_drives.reset(0.0)
        self.mpc.reset()
        self._p1, self._p2 = float(p1), float(p2)
        if not (math.isfinite(self._p1) and math.isfinite(self._p2)):
            self._p1 = self._p2 = self.model.p_s / 2
        self.supervisor.reset(float(position), self.supervisor.hydraulic_force(self._p1, self._p2))
        self.u = 0.0          # effective current of the last period, A
        self.i = 0.0          # commanded current of the last period, A
        self._u_eff = 0.0     # the valve's effective current of the last command, A (held periods)
        self._w_first = 0.0   # its friction feedforward term w_1 (held periods; x3' units)
        self.r_prev: float | None = None
        self.dropouts = 0
        self.dropouts_in_row = 0
        self.steps = 0
        self._was_holding = False
        d = self.diagnostics
        d.set_period(ControllerStatus.OK, QpKind.NONE, False, False)
        d.solve_time_s = d.qp_run_time_s = 0.0
        d.set_z(self.eso.z)

    def step(self, position: float, p1: float, p2: float, ref: np.ndarray) -> float:
        t0 = time.perf_counter()
        if self._period_args is not None and self.compiled_period and self.mpc.qp_hook is None:
            # the compiled path is set up (it stays so unless a qp_hook is set): checks in the call
            return self._step_compiled(position, p1, p2, ref, t0)
        r, still = check_reference_status(ref, self.preview)
        if self.compiled_period and self._n_delay == 0 and self.mpc.compiled_ready():
            return self._step_compiled(position, p1, p2, r, t0)
        n = self.preview
        pv, sup = self.model.pv, self.supervisor
        ok = finite_measurement(position, p1, p2)
        if ok:
            y = float(position)
            self._p1, self._p2 = float(p1), float(p2)
            z = self.eso.correct_at(y, p1, p2) if self._n_delay else self.eso.correct(y)
            self.dropouts_in_row = 0
            status = ControllerStatus.OK
        else:
            y = None
            z = (self.eso.skip_correction_at(self._p1, self._p2) if self._n_delay
                 else self.eso.skip_correction())
            self.dropouts += 1
            self.dropouts_in_row += 1
            status = ControllerStatus.REJECTED_INPUT
        pm1, pm2 = self._p1, self._p2
        f_h = sup.hydraulic_force(pm1, pm2)
        stuck = False
        if ok and self.sp.enabled:
            stuck = sup.observe(y, f_h)
            if stuck and self.sp.stuck_reset:
                z[0], z[1], z[2] = sup.rest_position(), 0.0, 0.0
                z[3] = K.stuck_disturbance(pv, pm1, pm2)
                if self._n_delay:
                    self.eso.assign_rest(z, pm1, pm2)
        if self.dropouts_in_row > self.max_dropouts or not (math.isfinite(z[0]) and math.isfinite(z[1])
                                                             and math.isfinite(z[2]) and math.isfinite(z[3])):
            return self._lost(position, z, status, t0)
        r_prev = self.r_prev if self.r_prev is not None else 2.0 * r[0] - r[1]
        self.friction.sequence(r, r_prev, self.ts, n, self._w)
        self.r_prev = float(r[0])
        y_est = float(z[0])
        # the entry test's velocity belongs to the same instant as the stuck test's samples, t_(k-d)
        # (SPEC 4.5): the prediction to t_(k+c) moves a stuck axis the valve keeps pushing
        v_sample = float(self.eso.delayed[1]) if self._n_delay else float(z[1])
        holding = sup.update(r, n, y, v_sample, still)
        if holding and not self._was_holding:
            self.mpc.reset()                      # a stale plan must not be shifted in later
        self._was_holding = holding
        w_seq = self._w
        if holding and self.sp.force_hold:
            # force law (1) of standstill.py: dF_h/dt = M (b u + w_s) -> F* with tau_F
            w_s = K.model_xi(pv, y_est, pm1, pm2) + K.stuck_disturbance(pv, pm1, pm2)
            rate = sup.force_rate(f_h) - w_s
            if self._n_delay:
                # Smith predictor on the force (SPEC 4.5): F_h(k+c) = F_h(k-d) + M Ts sum(b u + w_s)
                rate -= self.ts * self._force_drives.total() / self.sp.force_tau
            b = K.model_b(pv, y_est, pm1, pm2, rate)
            u_des = rate / b if b > 0.0 else 0.0
            info = None
            w_seq = self._w_zero
        else:
            ref_eff = r
            if holding:
                # earlier design (force_hold off): keep the force where it is, regulate to where it stands
                z[3] = K.stuck_disturbance(pv, pm1, pm2)
                self._ref_eff[:] = y_est
                ref_eff = self._ref_eff
                w_seq = self._w_zero
            x0 = self._x0
            x0[0], x0[1], x0[2] = z[0], z[1], z[2]
            du = self.mpc.solve(x0, float(z[3]), self.u, pm1, pm2, w_seq, ref_eff)
            u_des = self.u + du
            info = self.mpc.last_info
            if info["fallback"] is not None and status == ControllerStatus.OK:
                status = ControllerStatus.FALLBACK
        fin = self._fin
        eso = self.eso
        delayed = self._n_delay > 0
        tables = self._eso_tables
        finish_period(pv, self.dz.code, self.dz.u_dz, self.dz.width, u_des, self.i, self.du_max, self.u_max,
                      y_est, pm1, pm2, w_seq[0], self.friction.at_state, z, not delayed, tables[0],
                      tables[1], 0 if delayed else eso._k, tables[2], fin)
        i = float(fin[FIN_I])
        self.i = i
        self.u = float(fin[FIN_U])
        u_eff = fin[FIN_U_EFF]
        b = fin[FIN_B]
        self._u_eff, self._w_first = float(u_eff), float(w_seq[0])
        if delayed:
            eso.push_command(float(u_eff), float(w_seq[0] + fin[FIN_W_FRIC]))
        if self._n_delay:
            w_s = K.model_xi(pv, y_est, pm1, pm2) + K.stuck_disturbance(pv, pm1, pm2)
            self._force_drives.push(b * u_eff + w_s)
        self.steps += 1
        self._record(status, info, holding, stuck, z, t0)
        return i

    def _step_compiled(self, position, p1, p2, ref, t0: float) -> float:
        """:meth:`step` as one compiled call (:func:`eso_mpc_period`; no delay, DAQP set up). The call
        checks that ``ref`` is finite itself; what it cannot take (not a C-contiguous 1-D float64
        array long enough) goes through :func:`base.check_reference_status` first."""
        pos, q1, q2 = position, p1, p2
        if not finite_measurement(pos, q1, q2):
            pos = q1 = q2 = math.nan                # a dropout, whatever the caller passed
        r = ref
        # ``dtype is`` first: the common case (numpy's own float64 dtype object) without a comparison
        if (type(r) is not np.ndarray or (r.dtype is not _F64 and r.dtype != _F64) or r.ndim != 1
                or not r.flags.c_contiguous or r.shape[0] <= self.preview):
            r = np.ascontiguousarray(check_reference_status(ref, self.preview)[0])
        packed = self._period_args
        if packed is None:
            eso, sup, mpc = self.eso, self.supervisor, self.mpc
            table, scalars = pack_period_args((
                self.model.pv, eso._ad, eso._g, eso._lc, eso._zp, eso.z, eso._kv, sup.settings, sup.state,
                sup.hist, sup.noise.state, self._w, self._w_zero, self._ref_eff, self._x0, self._fin,
                mpc._cfg, *mpc.compiled_args()))
            packed = self._period_args = (table, table.table, scalars)
        out = self._pout
        i = eso_mpc_period_table(self._cs, self._ps, float(pos), float(q1), float(q2), r, packed[1],
                                 packed[2], out)
        if out[_OUT_REF_OK] == 0.0:
            raise ValueError("ref contains non-finite values")
        if out[_OUT_LOST] != 0.0:
            return self._lost(position, self.eso.z, STATUS_BY_CODE[int(out[PeriodOut.STATUS])], t0)
        wall = time.perf_counter() - t0
        d = self.diagnostics
        if out[_OUT_QP] == _QP_COMPILED:
            self.mpc.finish_compiled(wall)
            d.qp_run_time_s = wall
        else:
            d.qp_run_time_s = 0.0
        d.solve_time_s = wall
        return float(i)

    def _record(self, status: ControllerStatus, info: dict | None, holding: bool, stuck: bool, z: np.ndarray,
                t0: float) -> None:
        """The diagnostics of a Python step that commanded the valve (``info``: the MPC's ``last_info``,
        None in the hold's force law; ``z``: the estimate the step used)."""
        d = self.diagnostics
        if info is None:
            d.set_period(status, QpKind.HOLD, holding, stuck)
            d.qp_run_time_s = 0.0
        else:
            d.set_period(status, QpKind.STEPWISE, holding, stuck)
            d.set_stepwise_qp(info["qp_status"], info["iterations"], info["osqp_solve_time_s"],
                              info["osqp_run_time_s"])
        d.set_z(z)
        d.solve_time_s = time.perf_counter() - t0

    def hold(self, periods: int) -> None:
        """The plant held the last command for ``periods`` periods whose samples were not answered
        (real time: skipped samples; SPEC 9.3). The estimator runs over them as over dropouts,
        without a correction and with the held command's drive, so the next step's estimate is
        for its own sample time, not ``periods`` periods behind it. The MPC plan is kept; the
        friction sequence's previous reference is dropped (it is older than one period)."""
        if periods <= 0 or self.steps == 0:
            return
        pv, eso = self.model.pv, self.eso
        p1, p2, u_eff = self._p1, self._p2, self._u_eff
        at_state = self.friction.at_state
        for _ in range(int(periods)):
            if self._n_delay:
                z = eso.skip_correction_at(p1, p2)
                w_fric = K.friction_accel_term(pv, z[1], z[2]) if at_state else 0.0
                eso.push_command(u_eff, self._w_first + w_fric)
                y = float(z[0])
                w_s = K.model_xi(pv, y, p1, p2) + K.stuck_disturbance(pv, p1, p2)
                self._force_drives.push(K.model_b(pv, y, p1, p2, u_eff) * u_eff + w_s)
            else:
                z = eso.skip_correction()
                y = float(z[0])
                w = K.model_xi(pv, y, p1, p2) + self._w_first
                if at_state:
                    w += K.friction_accel_term(pv, z[1], z[2])
                eso.predict(K.model_b(pv, y, p1, p2, u_eff), u_eff, w)
        self.r_prev = None

    def _lost(self, position: float, z: np.ndarray, status: str, t0: float) -> float:
        """No usable measurement for too long (or a broken estimate): close the valve."""
        self.u = 0.0
        self.i = 0.0
        self._u_eff = self._w_first = 0.0   # the valve holds 0 A now (hold)
        fallback = self.supervisor.rest_position()
        self.eso.reset(float(position) if finite_measurement(position, 0.0, 0.0) else fallback)
        self._force_drives.reset(0.0)
        self.mpc.reset()
        self._was_holding = False
        d = self.diagnostics
        d.set_period(ControllerStatus.SENSOR_LOST if status != ControllerStatus.OK
                     else ControllerStatus.ESTIMATOR_RESET, QpKind.NONE, False, False)
        d.qp_run_time_s = 0.0
        d.set_z(self.eso.z)
        d.solve_time_s = time.perf_counter() - t0
        return 0.0
