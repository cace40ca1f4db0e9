"""Plant parameters (SPEC 1): typed, frozen, SI units, SPEC values as defaults.

Every field's docstring gives its unit. ``PlantParams.validate()`` refuses physically
meaningless values with the reason; ``PlantParams.scaled()`` builds the off-nominal plant
of the field case (SPEC 5, ``bolt_pattern``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace


def _check(cond: bool, what: str) -> None:
    if not cond:
        raise ValueError(what)


def _positive(obj: object, *names: str, prefix: str) -> None:
    for name in names:
        v = getattr(obj, name)
        _check(isinstance(v, int | float) and math.isfinite(v) and v > 0,
               f"{prefix}.{name} must be a finite number > 0, got {v!r}")


def _nonnegative(obj: object, *names: str, prefix: str) -> None:
    for name in names:
        v = getattr(obj, name)
        _check(isinstance(v, int | float) and math.isfinite(v) and v >= 0,
               f"{prefix}.{name} must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class FluidParams:
    """Oil and supply (SPEC 1, paper Table 1)."""

    beta_e: float = 700e6
    """Effective bulk modulus, Pa."""
    p_s: float = 7e6
    """Supply pressure, Pa."""
    p_0: float = 0.0
    """Return (tank) pressure, Pa."""
    rho: float = 850.0
    """Oil density, kg/m^3."""

    def validate(self, prefix: str = "fluid") -> None:
        _positive(self, "beta_e", "p_s", "rho", prefix=prefix)
        _check(math.isfinite(self.p_0) and 0 <= self.p_0 < self.p_s,
               f"{prefix}.p_0 must satisfy 0 <= p_0 < p_s, got p_0={self.p_0!r}, p_s={self.p_s!r}")


@dataclass(frozen=True)
class ValveParams:
    """Proportional valve (SPEC 2.1): current clamp, overlap dead zone, orifice law."""

    c_d: float = 0.67
    """Discharge coefficient, 1."""
    w_v: float = 1.7e-3
    """Area gradient of the spool, m (orifice area = w_v * x_v)."""
    k_v: float = 0.25
    """Spool gain x_v / i, m/A."""
    u_max: float = 0.020
    """Current limit, A; commands are clamped to +-u_max (SPEC 1, chosen)."""
    u_dz: float = 0.001
    """Overlap dead-zone half-width, A (SPEC 1, chosen): x_v = k_v sgn(i) max(|i| - u_dz, 0)."""
    dp_laminar: float = 1.0e4
    """Width of the laminar region of the regularised square root, Pa.

    The plant uses S(dp) = dp / (dp^2 + dp_laminar^2)^(1/4): linear (laminar) for
    |dp| << dp_laminar with slope 1/sqrt(dp_laminar), within 0.25 % of sign(dp) sqrt(|dp|)
    for |dp| > 10 dp_laminar (= 0.1 MPa = 1.4 % of p_s). 1e4 Pa keeps the orifice stiff
    enough to be realistic and soft enough for RK4 at 10 sub-steps per ms."""
    K_c: float = 7e-12
    """Flow-pressure coefficient, m^3/(s Pa). Linear analysis only; the plant uses the orifice law."""

    def validate(self, prefix: str = "valve") -> None:
        _positive(self, "c_d", "w_v", "k_v", "u_max", "dp_laminar", prefix=prefix)
        _nonnegative(self, "u_dz", "K_c", prefix=prefix)
        _check(self.u_dz < self.u_max,
               f"{prefix}.u_dz must be < u_max (else the valve never opens), got u_dz={self.u_dz!r}, "
               f"u_max={self.u_max!r}")

    def orifice_coefficient(self, fluid: FluidParams) -> float:
        """Orifice coefficient c_d w_v sqrt(2/rho): q [m^3/s] = coeff * x_v [m] * S(dp [Pa])."""
        return self.c_d * self.w_v * math.sqrt(2.0 / fluid.rho)


@dataclass(frozen=True)
class FrictionParams:
    """Stribeck + Coulomb + viscous friction (SPEC 2.2), in the axis's own units.

    F_f(v) = [F_c + (F_s - F_c) exp(-(|v|/v_f)^alpha)] sgn(v) + k_f v while sliding; while
    stuck (v = 0) it balances any net driving force up to the breakaway level F_s.
    Slew: N m and rad/s on the motor shaft; pitch: N and m/s on the piston.
    """

    coulomb: float
    """Coulomb level F_c (T_cb), N m or N."""
    static: float
    """Breakaway level F_s (T_s), N m or N; must be >= coulomb."""
    v_stribeck: float
    """Stribeck velocity v_f, rad/s or m/s."""
    alpha: float = 1.0
    """Stribeck exponent alpha_f, 1."""
    viscous: float = 0.0
    """Viscous coefficient k_f, N m s/rad or N s/m."""

    def validate(self, prefix: str = "friction") -> None:
        _nonnegative(self, "coulomb", "static", "viscous", prefix=prefix)
        _positive(self, "v_stribeck", "alpha", prefix=prefix)
        _check(self.static >= self.coulomb,
               f"{prefix}.static (breakaway) must be >= coulomb, got static={self.static!r}, "
               f"coulomb={self.coulomb!r}")

    def scaled(self, factor: float) -> FrictionParams:
        """All friction forces (Coulomb, breakaway, viscous) times ``factor``."""
        return replace(self, coulomb=self.coulomb * factor, static=self.static * factor,
                       viscous=self.viscous * factor)


def _slew_friction() -> FrictionParams:
    return FrictionParams(coulomb=20.0, static=30.0, v_stribeck=0.5, alpha=1.0, viscous=1.0)


def _pitch_friction() -> FrictionParams:
    return FrictionParams(coulomb=300.0, static=450.0, v_stribeck=0.01, alpha=1.0, viscous=500.0)


@dataclass(frozen=True)
class SlewParams:
    """Slewing axis: valve-controlled hydraulic motor + worm gear (SPEC 2.3).

    Motor-shaft coordinates inside the plant; the output is the gear angle theta_w = theta_m / n.
    """

    D_m: float = 5e-5
    """Motor displacement, m^3/rad."""
    V_mt: float = 4.5e-4
    """Total motor chamber volume, m^3 (V_1 = V_2 = V_mt / 2)."""
    C_im: float = 2.336e-12
    """Internal leakage, m^3/(s Pa)."""
    n: float = 40.0
    """Worm-gear ratio theta_m / theta_w, 1."""
    J_m: float = 0.02
    """Motor-side inertia, kg m^2."""
    J_w: float = 300.0
    """Gear-side inertia, kg m^2 (J_t = J_m + J_w / n^2)."""
    B_m: float = 0.5
    """Motor-side damping, N m s/rad."""
    B_w: float = 200.0
    """Gear-side damping, N m s/rad (B_t = B_m + B_w / n^2)."""
    friction: FrictionParams = field(default_factory=_slew_friction)
    """Motor-shaft friction (N m, rad/s)."""
    theta_min: float = 0.0
    """Lower hard stop, rad at the gear."""
    theta_max: float = 2.0
    """Upper hard stop, rad at the gear."""
    stop_stiffness: float = 5.0e6
    """Hard-stop contact stiffness on the motor shaft, N m/rad (contact mode ~4900 rad/s)."""
    stop_damping: float = 2.0e3
    """Hard-stop contact damping on the motor shaft, N m s/rad (about critical)."""
    substeps: int = 10
    """RK4 sub-steps per control period (SPEC 2.7: >= 10 at 1 ms)."""

    @property
    def J_t(self) -> float:
        """Total inertia on the motor shaft J_m + J_w / n^2, kg m^2."""
        return self.J_m + self.J_w / self.n ** 2

    @property
    def B_t(self) -> float:
        """Total damping on the motor shaft B_m + B_w / n^2, N m s/rad."""
        return self.B_m + self.B_w / self.n ** 2

    def validate(self, prefix: str = "slew") -> None:
        _positive(self, "D_m", "V_mt", "n", "J_m", "J_w", "stop_stiffness", prefix=prefix)
        _nonnegative(self, "C_im", "B_m", "B_w", "stop_damping", prefix=prefix)
        _check(math.isfinite(self.theta_min) and math.isfinite(self.theta_max)
               and self.theta_min < self.theta_max,
               f"{prefix}: need theta_min < theta_max, got {self.theta_min!r}, {self.theta_max!r}")
        _check(isinstance(self.substeps, int) and self.substeps >= 1,
               f"{prefix}.substeps must be an integer >= 1, got {self.substeps!r}")
        self.friction.validate(prefix + ".friction")


@dataclass(frozen=True)
class PitchParams:
    """Pitching axis: valve-controlled asymmetric cylinder (SPEC 2.4).

    V_1 = V_10 + A_1 y, V_2 = V_20 + A_2 (L - y); load F = F_0 + F_dist(t) opposes extension.
    """

    A_1: float = 0.003848
    """Cap-side piston area, m^2."""
    A_2: float = 0.003044
    """Rod-side annulus area, m^2."""
    m_c: float = 10.0
    """Mass referred to the piston, kg."""
    L: float = 0.18
    """Stroke, m (end stops at 0 and L)."""
    V_10: float = 2.0e-3
    """Cap-side dead volume, m^3."""
    V_20: float = 2.0e-3
    """Rod-side dead volume, m^3."""
    C_ic: float = 2.336e-12
    """Internal leakage, m^3/(s Pa)."""
    B_c: float = 2000.0
    """Viscous damping, N s/m."""
    friction: FrictionParams = field(default_factory=_pitch_friction)
    """Piston friction (N, m/s)."""
    F_0: float = 2000.0
    """Static load opposing extension (arm weight via the linkage), N."""
    stop_stiffness: float = 1.0e9
    """End-stop contact stiffness, N/m (contact mode ~1e4 rad/s)."""
    stop_damping: float = 2.0e5
    """End-stop contact damping, N s/m (about critical)."""
    substeps: int = 20
    """RK4 sub-steps per control period (SPEC 2.7: >= 20 at 1 ms)."""

    def validate(self, prefix: str = "pitch") -> None:
        _positive(self, "A_1", "A_2", "m_c", "L", "V_10", "V_20", "stop_stiffness", prefix=prefix)
        _nonnegative(self, "C_ic", "B_c", "stop_damping", prefix=prefix)
        _check(math.isfinite(self.F_0), f"{prefix}.F_0 must be finite, got {self.F_0!r}")
        _check(isinstance(self.substeps, int) and self.substeps >= 1,
               f"{prefix}.substeps must be an integer >= 1, got {self.substeps!r}")
        self.friction.validate(prefix + ".friction")


@dataclass(frozen=True)
class LinkageParams:
    """Pitch linkage geometry (SPEC 1, 2.5; paper Fig. 5)."""

    a: float = 0.60
    """Boom-side link length, m."""
    b: float = 0.25
    """Arm-side link length, m."""
    beta: float = math.radians(30.0)
    """Included angle at y = 0, rad."""

    @property
    def c(self) -> float:
        """Cylinder length at y = 0, sqrt(a^2 + b^2 - 2 a b cos(beta)), m."""
        return math.sqrt(self.a ** 2 + self.b ** 2 - 2 * self.a * self.b * math.cos(self.beta))

    def validate(self, prefix: str = "linkage") -> None:
        _positive(self, "a", "b", "beta", prefix=prefix)
        _check(self.beta < math.pi, f"{prefix}.beta must be < pi rad, got {self.beta!r}")


@dataclass(frozen=True)
class PlantParams:
    """The whole plant (SPEC 1-2). Defaults are the SPEC's nominal plant."""

    fluid: FluidParams = field(default_factory=FluidParams)
    valve: ValveParams = field(default_factory=ValveParams)
    slew: SlewParams = field(default_factory=SlewParams)
    pitch: PitchParams = field(default_factory=PitchParams)
    linkage: LinkageParams = field(default_factory=LinkageParams)

    def validate(self) -> PlantParams:
        """Raise ValueError naming the offending field and the reason; return self if valid."""
        for f in fields(self):
            part = getattr(self, f.name)
            _check(hasattr(part, "validate"), f"{f.name} must be a parameter dataclass, got {part!r}")
            part.validate(f.name)
        return self

    def scaled(self, J_t_scale: float = 1.0, beta_e_scale: float = 1.0, friction_scale: float = 1.0,
               dead_zone_scale: float = 1.0) -> PlantParams:
        """Off-nominal copy (SPEC 5, bolt_pattern): the true plant differs from the controller's model.

        - ``J_t_scale``: slew J_m and J_w (so J_t) times the factor (the SPEC names J_t only;
          the cylinder mass m_c stays nominal);
        - ``beta_e_scale``: bulk modulus times the factor;
        - ``friction_scale``: every friction force (Coulomb, breakaway, viscous k_f) on both axes;
        - ``dead_zone_scale``: valve dead-zone half-width u_dz times the factor.
        The result is validated (e.g. a dead zone scaled past u_max is refused).
        """
        for name, s in (("J_t_scale", J_t_scale), ("beta_e_scale", beta_e_scale),
                        ("friction_scale", friction_scale), ("dead_zone_scale", dead_zone_scale)):
            _check(isinstance(s, int | float) and math.isfinite(s) and s > 0,
                   f"{name} must be a finite number > 0, got {s!r}")
        out = replace(
            self,
            fluid=replace(self.fluid, beta_e=self.fluid.beta_e * beta_e_scale),
            valve=replace(self.valve, u_dz=self.valve.u_dz * dead_zone_scale),
            slew=replace(self.slew, J_m=self.slew.J_m * J_t_scale, J_w=self.slew.J_w * J_t_scale,
                         friction=self.slew.friction.scaled(friction_scale)),
            pitch=replace(self.pitch, friction=self.pitch.friction.scaled(friction_scale)),
        )
        return out.validate()
