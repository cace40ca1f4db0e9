"""The diagnostics record of one ESO + LTV-MPC step (SPEC 4.2a, 8), read where the step wrote it.

:class:`base.StepDiagnostics` is a record a step overwrites field by field. For the MPC that cost
~4 us a period: 17 writes, and the reads behind them, most of which nobody looks at in that period
(README, Benchmarks). :class:`EsoMpcDiagnostics` offers the same fields under the same
names, but each field is read when it is asked for, from the vectors the step writes anyway:

* the period's outcome :data:`PeriodOut` (status, hold, stuck, what kind of QP ran, the estimate
  the step used), written by the compiled period (:func:`eso_mpc.eso_mpc_period`) or by the
  Python step;
* the MPC's ``out`` vector (DAQP's exit code, iterations and solve time: ``ltv_mpc.OUT_*``);
* the controller's state (``eso_mpc.CtrlSlot``: dropouts, effective current), the MPC's counters
  and the standstill supervisor's state (entries, slips, force target, noise).

Counters are read live: they are the controller's own, so they can never disagree with it. A
period in the compiled path writes nothing into the record beyond :data:`PeriodOut` and its wall
time.
"""
from __future__ import annotations

from enum import IntEnum

import numpy as np
from drillarm_description.slots import SlotLayout
from drillarm_msgs_py.diagnostics import ControllerStatus

from .base import Z_SIZE
from .ltv_mpc import OUT_INPUTS_OK, PLAN_FALLBACKS
from .qp_backends import DAQP_OUT_ITER, DAQP_OUT_SOLVE_TIME, daqp_status

STATUS_BY_CODE: tuple[ControllerStatus, ...] = (
    ControllerStatus.OK, ControllerStatus.REJECTED_INPUT, ControllerStatus.FALLBACK,
    ControllerStatus.SENSOR_LOST, ControllerStatus.ESTIMATOR_RESET, ControllerStatus.UNSTABLE)
"""ControllerStatus by :data:`PeriodOut` STATUS code (the compiled period writes the first three)."""
STATUS_CODE: dict[ControllerStatus, int] = {s: i for i, s in enumerate(STATUS_BY_CODE)}


class QpKind(IntEnum):
    """What ran in place of (or as) the QP this period: :data:`PeriodOut` QP."""

    NONE = 0
    """No QP: a reset or a lost measurement."""
    HOLD = 1
    """The standstill force law held the axis (qp_status 'hold')."""
    COMPILED = 2
    """The compiled MPC period: its outcome is in the MPC's ``out`` vector."""
    STEPWISE = 3
    """The Python MPC period (first DAQP period, OSQP, a delay model, a qp_hook): its outcome is
    kept in the record's own fields."""


PeriodOut = SlotLayout.define("PeriodOut", [(0, (
    ("REF_OK", "0: the reference preview has a non-finite value: refused, nothing touched"),
    ("LOST", "1: the estimate is lost (dropouts or non-finite): the caller closes the valve"),
    ("I", "valve command, A"),
    ("STATUS", "ControllerStatus code (STATUS_BY_CODE): the compiled period writes 0 ok, 1 rejected "
               "input, 2 fallback"),
    ("HOLDING", "1: in the hold"),
    ("STUCK", "1: stuck"),
    ("QP", "QpKind of the period"),
    ("Z1", "the estimate the step used: z1, rad or m"),
    ("Z2", "z2, rad/s or m/s"),
    ("Z3", "z3, rad/s^2 or m/s^2"),
    ("Z4", "z4, the lumped disturbance, x3' units"),
))], module=__name__, summary="Outcome of one ESO + MPC period (:func:`eso_mpc.eso_mpc_period` writes it, "
                              "the Python step too); :class:`EsoMpcDiagnostics` reads it.")

_NO_STEPWISE = ("", 0, 0.0, 0.0)
_HOLD, _COMPILED, _STEPWISE = int(QpKind.HOLD), int(QpKind.COMPILED), int(QpKind.STEPWISE)
"""Plain ints: a numpy scalar compared with an IntEnum member takes a slow path (~4 us)."""


class EsoMpcDiagnostics:
    """The :class:`base.StepDiagnostics` fields of an :class:`eso_mpc.EsoMpcController`, each read when
    asked (module docstring). Written by the controller only: ``status``, ``holding``, ``stuck``,
    ``z`` and the QP kind land in :data:`PeriodOut`; ``solve_time_s`` and ``qp_run_time_s`` are plain
    attributes set once a period."""

    __slots__ = ("_pout", "_mout", "_cs", "_ist", "_w", "_sup", "z", "solve_time_s", "qp_run_time_s",
                 "_stepwise", "_u_slot", "_dropouts_slot")

    has_z = True
    """An ESO estimate exists from the first reset on."""
    reason = ""
    """Only the divergence monitor of PID and ADRC gives a reason."""

    def __init__(self, pout: np.ndarray, mout: np.ndarray, cs: np.ndarray, ist: np.ndarray, w: np.ndarray,
                 supervisor, u_slot: int, dropouts_slot: int):
        """``pout``: :data:`PeriodOut`; ``mout``: the MPC's out vector; ``cs``: the controller's state
        (``u_slot``, ``dropouts_slot``: its slots); ``ist``: the MPC's counters; ``w``: the friction
        sequence; ``supervisor``: the :class:`standstill.StandstillSupervisor`."""
        self._pout, self._mout, self._cs, self._ist, self._w = pout, mout, cs, ist, w
        self._sup = supervisor
        self._u_slot, self._dropouts_slot = u_slot, dropouts_slot
        self.z = pout[PeriodOut.Z1:PeriodOut.Z4 + 1]
        """The estimate after the step, [z1, z2, z3, z4] (a view of :data:`PeriodOut`)."""
        self.solve_time_s = 0.0
        """Wall time of the whole step, s (never enters the control law)."""
        self.qp_run_time_s = 0.0
        """The QP backend's whole call, s (the compiled period: the whole period's call)."""
        self._stepwise = _NO_STEPWISE     # (qp_status, iterations, solve time, run time) of a Python QP

    # --- what the step writes ----------------------------------------------------------------
    def set_z(self, z) -> None:
        """Copy the estimate ``z`` (length Z_SIZE) into the record (no allocation)."""
        self.z[:] = z

    def set_period(self, status: ControllerStatus, kind: QpKind, holding: bool, stuck: bool) -> None:
        """The Python step's outcome (the compiled period writes the same slots itself)."""
        p = self._pout
        p[PeriodOut.STATUS] = STATUS_CODE[status]
        p[PeriodOut.QP] = kind
        p[PeriodOut.HOLDING] = 1.0 if holding else 0.0
        p[PeriodOut.STUCK] = 1.0 if stuck else 0.0

    def set_stepwise_qp(self, qp_status: str, iterations: int, solve_time_s: float,
                        run_time_s: float) -> None:
        """The outcome of a QP the Python step solved (:attr:`QpKind.STEPWISE`)."""
        self._stepwise = (qp_status, int(iterations), float(solve_time_s), float(run_time_s))
        self.qp_run_time_s = float(run_time_s)

    # --- the fields ----------------------------------------------------------------------------
    @property
    def status(self) -> ControllerStatus:
        return STATUS_BY_CODE[int(self._pout[PeriodOut.STATUS])]

    @property
    def holding(self) -> bool:
        """The standstill supervisor holds the axis (SPEC 4.2a): no QP this period."""
        return self._pout[PeriodOut.HOLDING] != 0.0

    @property
    def stuck(self) -> bool:
        return self._pout[PeriodOut.STUCK] != 0.0

    @property
    def qp_status(self) -> str:
        """The QP solver's status of this period ('' without a QP, 'hold' in a hold)."""
        kind = int(self._pout[PeriodOut.QP])
        if kind == _COMPILED:
            return daqp_status(self._mout) if self._mout[OUT_INPUTS_OK] != 0.0 else "invalid_qp"
        if kind == _STEPWISE:
            return self._stepwise[0]
        return "hold" if kind == _HOLD else ""

    @property
    def iterations(self) -> int:
        kind = int(self._pout[PeriodOut.QP])
        if kind == _COMPILED:
            return int(self._mout[DAQP_OUT_ITER]) if self._mout[OUT_INPUTS_OK] != 0.0 else 0
        return self._stepwise[1] if kind == _STEPWISE else 0

    @property
    def qp_solve_time_s(self) -> float:
        """The QP solver's own solve time, s."""
        kind = int(self._pout[PeriodOut.QP])
        if kind == _COMPILED:
            return float(self._mout[DAQP_OUT_SOLVE_TIME]) if self._mout[OUT_INPUTS_OK] != 0.0 else 0.0
        return self._stepwise[2] if kind == _STEPWISE else 0.0

    @property
    def fallbacks(self) -> int:
        """QP failures so far (the fallback command was applied)."""
        return int(self._ist[PLAN_FALLBACKS])

    @property
    def rejected_inputs(self) -> int:
        """Non-finite measurements dropped so far."""
        return int(self._cs[self._dropouts_slot])

    @property
    def u_effective_A(self) -> float:
        """The current the valve gives after its dead zone (model units), A."""
        return float(self._cs[self._u_slot])

    @property
    def friction_ff(self) -> float:
        """The friction feedforward w_1 of the last period that computed one, x3' units."""
        return float(self._w[0])

    @property
    def hold_entries(self) -> int:
        return self._sup.entries

    @property
    def slips(self) -> int:
        return self._sup.slips

    @property
    def hold_force_target(self) -> float:
        """The force target F* of the hold, N or N m."""
        return self._sup.f_target

    @property
    def noise_sigma(self) -> float:
        """The supervisor's estimate of the position noise, rad or m."""
        return self._sup.noise.sigma

    def __repr__(self) -> str:
        fields = ("status", "solve_time_s", "fallbacks", "rejected_inputs", "holding", "qp_status",
                  "qp_solve_time_s", "qp_run_time_s", "iterations", "u_effective_A", "stuck", "friction_ff",
                  "hold_entries", "slips", "hold_force_target", "noise_sigma")
        body = ", ".join(f"{f}={getattr(self, f)!r}" for f in fields)
        return f"EsoMpcDiagnostics({body}, z={self.z.tolist()})"


if PeriodOut.Z4 - PeriodOut.Z1 + 1 != Z_SIZE:  # pragma: no cover - a layout edit that forgot a slot
    raise ImportError("PeriodOut must hold the whole estimate (Z_SIZE slots)")
