"""Emulated vehicle dynamics: planar + altitude point models stepped at a fixed ``dt`` (pure).

World frame ENU [m, m/s]; ``step(state, setpoint, dt, params) -> state``.  Models:
``"single_integrator"`` is eq. (4), ``y_dot = u`` (no speed limit on a velocity setpoint);
``"second_order"`` is a velocity loop ``v_dot = sat_{a_max}((v_cmd - v) / tau_v)`` with the
command limited to ``v_max``; ``"multicopter"`` is PX4's velocity loop with its lag, limits and
an optional wind (:mod:`world.multicopter`, its parameters ``VehicleParams.multicopter``; the
wind [m/s] is an argument of :func:`step`, the other models ignore it).  Position, hold and
land setpoints go through a P position loop ``sat_{v_max_pos}(kp (p_sp - p))`` like PX4's
(``kp_pos``; a multicopter's ``multicopter.kp_xy`` horizontally; a position setpoint's velocity
is fed forward, inside the saturation); idle (disarmed) stays put (falling is not modelled); z
never goes below the ground.  The point models' integrations are exact for a command held over
the step (a saturated ramp, then the exponential; the multicopter's is a fixed-step
integration); the outer position loop is sampled once per step."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from world import multicopter
from world.multicopter import LoopState, MulticopterParams

Vec3 = tuple[float, float, float]

MODELS = ("single_integrator", "second_order", "multicopter")

_CALM: Vec3 = (0.0, 0.0, 0.0)

_MAY_BE_INFINITE = frozenset({"a_max", "v_max", "v_max_pos"})

GROUND_Z = 0.0  # Height of the ground [m; world frame, z up].


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of one vehicle: position [m], velocity [m/s] (world ENU); ``loop``: the
    multicopter's velocity-loop memory (None: settled, or another model)."""

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)
    loop: LoopState | None = None


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Parameters of a vehicle model; unknown or out-of-range values raise ``ValueError``."""

    model: str = "single_integrator"  # one of MODELS
    tau_v: float = 0.15  # velocity-loop time constant [s] (second_order)
    a_max: float = 4.0  # acceleration norm limit [m/s^2] (second_order; inf = none)
    v_max: float = 5.0  # speed limit of the velocity command [m/s] (second_order; inf = none)
    kp_pos: float = 1.0  # position-loop gain [1/s]
    v_max_pos: float = 2.0  # speed limit of the position loop [m/s] (inf = none)
    land_speed: float = 0.5  # descent speed while landing [m/s]
    multicopter: MulticopterParams = field(default_factory=MulticopterParams)  # (multicopter)

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"VehicleParams.model: {self.model!r} is not one of {MODELS}")
        for name in ("tau_v", "a_max", "v_max", "kp_pos", "v_max_pos", "land_speed"):
            value = getattr(self, name)
            may_be_inf = name in _MAY_BE_INFINITE
            if not (
                isinstance(value, int | float)
                and not isinstance(value, bool)
                and value > 0
                and (math.isfinite(value) or (may_be_inf and value == math.inf))
            ):
                limit = "> 0 (inf allowed)" if may_be_inf else "> 0 and finite"
                raise ValueError(f"VehicleParams.{name}: must be a number {limit}, got {value!r}")


def params_from_mapping(values: Mapping[str, object]) -> VehicleParams:
    """Build :class:`VehicleParams` from a config table; an unknown key is an error naming it."""
    known = {f.name for f in fields(VehicleParams)}
    for key in values:
        if key not in known:
            raise ValueError(f"vehicle parameter {key!r} is unknown (known: {sorted(known)})")
    given = dict(values)
    mc = given.get("multicopter")
    if isinstance(mc, Mapping):
        mc_known = {f.name for f in fields(MulticopterParams)}
        for key in mc:
            if key not in mc_known:
                known_mc = sorted(mc_known)
                raise ValueError(f"multicopter parameter {key!r} is unknown (known: {known_mc})")
        given["multicopter"] = MulticopterParams(**mc)
    return VehicleParams(**given)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class VelocitySetpoint:
    """Track this velocity [m/s; world ENU]."""

    velocity: Vec3


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """Fly to this position [m; world ENU] through the P position loop, with ``velocity``
    [m/s; world ENU] fed forward: ``sat_{v_max_pos}(velocity + kp_pos (position - p))``."""

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class HoldSetpoint:
    """Hold the position latched when the hold began [m; world ENU]."""

    position: Vec3


@dataclass(frozen=True, slots=True)
class LandSetpoint:
    """Descend at ``land_speed`` to z = 0 over the latched horizontal position (x, y) [m]."""

    position_xy: tuple[float, float]


@dataclass(frozen=True, slots=True)
class IdleSetpoint:
    """Motors off: no motion."""


Setpoint = VelocitySetpoint | PositionSetpoint | HoldSetpoint | LandSetpoint | IdleSetpoint


def hold_here(state: VehicleState) -> HoldSetpoint:
    """A hold latched at the current position."""
    return HoldSetpoint(state.position)


def land_here(state: VehicleState) -> LandSetpoint:
    """A landing latched over the current horizontal position."""
    return LandSetpoint((state.position[0], state.position[1]))


def is_landed(state: VehicleState, z_tol: float = 0.01, v_tol: float = 0.1) -> bool:
    """Land detector: on the ground (z <= ``z_tol`` [m]) and slower than ``v_tol`` [m/s]."""
    return state.position[2] - GROUND_Z <= z_tol and _norm(state.velocity) <= v_tol


def step(
    state: VehicleState,
    setpoint: Setpoint,
    dt: float,
    params: VehicleParams,
    wind: Vec3 = _CALM,
) -> VehicleState:
    """Advance ``state`` by ``dt`` [s] while tracking ``setpoint`` in ``wind`` [m/s; world
    ENU] (both held over the step; only the multicopter feels the wind)."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if isinstance(setpoint, IdleSetpoint):
        return VehicleState(state.position, (0.0, 0.0, 0.0))
    if params.model == "single_integrator":
        new = _step_single_integrator(state, setpoint, dt, params)
    elif params.model == "multicopter":
        return _step_multicopter(state, setpoint, dt, params, wind)
    else:
        new = _step_second_order(state, setpoint, dt, params)
    return _clamp_ground(new)


def command_velocity(state: VehicleState, setpoint: Setpoint, params: VehicleParams) -> Vec3:
    """Velocity command [m/s; world ENU] the outer loops produce for ``setpoint`` at ``state``."""
    p = state.position
    if isinstance(setpoint, VelocitySetpoint):
        return _vec3(setpoint.velocity)
    if isinstance(setpoint, PositionSetpoint):
        return _position_loop(p, _led(setpoint, params), params)
    if isinstance(setpoint, HoldSetpoint):
        return _position_loop(p, setpoint.position, params)
    if isinstance(setpoint, LandSetpoint):
        x, y = setpoint.position_xy
        vx, vy, _ = _position_loop((p[0], p[1], 0.0), (x, y, 0.0), params)
        vz = -params.land_speed if p[2] > GROUND_Z else 0.0
        return (vx, vy, vz)
    if isinstance(setpoint, IdleSetpoint):
        return (0.0, 0.0, 0.0)
    raise TypeError(f"unknown setpoint {setpoint!r}")


def _step_single_integrator(
    state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams
) -> VehicleState:
    p = state.position
    tau = 1.0 / params.kp_pos
    if isinstance(setpoint, VelocitySetpoint):
        v = _vec3(setpoint.velocity)
        return VehicleState((p[0] + dt * v[0], p[1] + dt * v[1], p[2] + dt * v[2]), v)
    if isinstance(setpoint, PositionSetpoint):
        p1, _ = _approach3(p, _led(setpoint, params), tau, params.v_max_pos, dt)
    elif isinstance(setpoint, HoldSetpoint):
        p1, _ = _approach3(p, _vec3(setpoint.position), tau, params.v_max_pos, dt)
    elif isinstance(setpoint, LandSetpoint):
        x, y = setpoint.position_xy
        (x1, y1, _), _ = _approach3((p[0], p[1], 0.0), (x, y, 0.0), tau, params.v_max_pos, dt)
        z1 = max(GROUND_Z, p[2] - params.land_speed * dt) if p[2] > GROUND_Z else p[2]
        p1 = (x1, y1, z1)
    else:
        raise TypeError(f"unknown setpoint {setpoint!r}")
    return VehicleState(p1, command_velocity(VehicleState(p1), setpoint, params))


def _step_second_order(
    state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams
) -> VehicleState:
    v_cmd = _clip_norm3(command_velocity(state, setpoint, params), params.v_max)
    v1, v_integral = _approach3(state.velocity, v_cmd, params.tau_v, params.a_max, dt)
    x, y, z = state.position
    return VehicleState((v_integral[0] + x, v_integral[1] + y, v_integral[2] + z), v1)


def _step_multicopter(
    state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams, wind: Vec3
) -> VehicleState:
    """The multicopter's step; on the ground with no climb asked it sits still (no drift in
    the wind, a fresh loop), as a landed vehicle does."""
    v_sp = command_velocity(state, setpoint, params)
    loop = state.loop if state.loop is not None else multicopter.at_rest(state.velocity)
    p1, v1, loop1 = multicopter.advance(
        state.position, state.velocity, loop, v_sp, wind, dt, params.multicopter
    )
    if p1[2] <= GROUND_Z and v_sp[2] <= 0.0:
        return VehicleState((p1[0], p1[1], GROUND_Z))
    return VehicleState(p1, v1, loop1)


def _gains(params: VehicleParams) -> tuple[float, float]:
    """The position loop's horizontal and vertical gains [1/s]."""
    kp = params.kp_pos
    return (params.multicopter.kp_xy, kp) if params.model == "multicopter" else (kp, kp)


def _led(setpoint: PositionSetpoint, params: VehicleParams) -> Vec3:
    """The position the P loop aims at so that its output carries the feed-forward:
    ``kp (p_sp + v_ff / kp - p) = v_ff + kp (p_sp - p)`` [m]."""
    (x, y, z), (vx, vy, vz) = setpoint.position, setpoint.velocity
    if vx == 0.0 and vy == 0.0 and vz == 0.0:
        return _vec3(setpoint.position)
    k_xy, k_z = _gains(params)
    return (x + vx / k_xy, y + vy / k_xy, z + vz / k_z)


def _position_loop(p: Vec3, p_sp: Vec3, params: VehicleParams) -> Vec3:
    """P position loop: ``sat_{v_max_pos}(kp (p_sp - p))`` [m/s]."""
    k_xy, k_z = _gains(params)
    u = (k_xy * (p_sp[0] - p[0]), k_xy * (p_sp[1] - p[1]), k_z * (p_sp[2] - p[2]))
    return _clip_norm3(u, params.v_max_pos)


def _approach3(x0: Vec3, xt: Vec3, tau: float, rate_max: float, dt: float) -> tuple[Vec3, Vec3]:
    """Exact ``(x, integral of x)`` of ``x_dot = sat_{rate_max}((xt - x) / tau)`` over ``dt``,
    ``xt`` fixed: a saturated ramp, then the exponential."""
    a0, a1, a2 = x0
    b0, b1, b2 = xt
    e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
    n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if n == 0.0:
        return (float(a0), float(a1), float(a2)), (a0 * dt, a1 * dt, a2 * dt)
    s0, s1, s2 = a0, a1, a2
    i0 = i1 = i2 = 0.0
    t_left = dt
    if n > rate_max * tau:
        u0, u1, u2 = e0 / n, e1 / n, e2 / n
        t_sat = (n - rate_max * tau) / rate_max
        t_ramp = min(t_sat, dt)
        s0 = a0 + rate_max * t_ramp * u0
        s1 = a1 + rate_max * t_ramp * u1
        s2 = a2 + rate_max * t_ramp * u2
        half = 0.5 * rate_max * t_ramp * t_ramp
        i0, i1, i2 = a0 * t_ramp + half * u0, a1 * t_ramp + half * u1, a2 * t_ramp + half * u2
        t_left = dt - t_ramp
        if t_left <= 0.0:
            return (s0, s1, s2), (i0, i1, i2)
    decay = math.exp(-t_left / tau)
    c0, c1, c2 = b0 - s0, b1 - s1, b2 - s2
    om = 1.0 - decay
    return (
        (b0 - c0 * decay, b1 - c1 * decay, b2 - c2 * decay),
        (
            i0 + b0 * t_left - c0 * tau * om,
            i1 + b1 * t_left - c1 * tau * om,
            i2 + b2 * t_left - c2 * tau * om,
        ),
    )


def _clamp_ground(state: VehicleState) -> VehicleState:
    x, y, z = state.position
    if z >= GROUND_Z:
        return state
    vx, vy, vz = state.velocity
    return VehicleState((x, y, GROUND_Z), (vx, vy, max(vz, 0.0)))


def _norm(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _clip_norm3(v: Vec3, limit: float) -> Vec3:
    """``v`` scaled down to norm ``limit`` if longer."""
    c0, c1, c2 = v
    n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if n <= limit:
        return v
    return (c0 * limit / n, c1 * limit / n, c2 * limit / n)


def _vec3(v: tuple[float, ...]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
