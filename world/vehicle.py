"""Emulated vehicle dynamics: planar + altitude point models stepped at a fixed ``dt`` (pure).

World frame ENU [m, m/s]; ``step(state, setpoint, dt, params, wind) -> state``.  Models
(docs/VEHICLES.md): ``"single_integrator"``, eq. (4) ``y_dot = u``; ``"second_order"``,
``v_dot = sat_{a_max}((v_cmd - v) / tau_v)`` with ``|v_cmd| <= v_max``; ``"multicopter"``,
PX4's velocity loop in a wind (:mod:`world.multicopter`; the other models ignore the wind).
Position, hold and land setpoints go through a P loop ``sat_{v_max_pos}(v_ff + kp (p_sp - p))``
like PX4's (a multicopter's horizontal gain is ``multicopter.kp_xy``), sampled once per step.
Idle (disarmed) stays put (falling is not modelled); z never goes below the ground.  The point
models integrate a command held over the step exactly (a saturated ramp, then the exponential)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from world import multicopter
from world.multicopter import LoopState, MulticopterParams, clip_norm
from world.numbers import check_number

Vec3 = tuple[float, float, float]

MODELS = ("single_integrator", "second_order", "multicopter")

_CALM: Vec3 = (0.0, 0.0, 0.0)

_MAY_BE_INFINITE = frozenset({"a_max", "v_max", "v_max_pos"})

GROUND_Z = 0.0  # Height of the ground [m; world frame, z up].


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Position [m], velocity [m/s] (world ENU); ``loop``: the multicopter's velocity-loop
    memory (None: settled, or another model)."""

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
            check_number("VehicleParams", name, getattr(self, name), inf=name in _MAY_BE_INFINITE)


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
    return state.position[2] - GROUND_Z <= z_tol and math.hypot(*state.velocity) <= v_tol


def step(
    state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams, wind: Vec3 = _CALM
) -> VehicleState:
    """Advance ``state`` by ``dt`` [s] while tracking ``setpoint`` in ``wind`` [m/s; world
    ENU] (both held over the step; only the multicopter feels the wind)."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if isinstance(setpoint, IdleSetpoint):
        return VehicleState(state.position, (0.0, 0.0, 0.0))
    if params.model == "multicopter":
        return _step_multicopter(state, setpoint, dt, params, wind)
    if params.model == "single_integrator":
        new = _step_single_integrator(state, setpoint, dt, params)
    else:
        new = _step_second_order(state, setpoint, dt, params)
    return _clamp_ground(new)


def command_velocity(state: VehicleState, setpoint: Setpoint, params: VehicleParams) -> Vec3:
    """Velocity command [m/s; world ENU] the outer loops produce for ``setpoint`` at ``state``."""
    p = state.position
    if isinstance(setpoint, VelocitySetpoint):
        return _vec3(setpoint.velocity)
    if isinstance(setpoint, PositionSetpoint | HoldSetpoint):
        return _position_loop(p, _aim(setpoint, params), params)
    if isinstance(setpoint, LandSetpoint):
        x, y = setpoint.position_xy
        vx, vy, _ = _position_loop((p[0], p[1], 0.0), (x, y, 0.0), params)
        return (vx, vy, -params.land_speed if p[2] > GROUND_Z else 0.0)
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
    if isinstance(setpoint, PositionSetpoint | HoldSetpoint):
        p1, _ = _approach3(p, _aim(setpoint, params), tau, params.v_max_pos, dt)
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
    v_cmd = _vec3(clip_norm(command_velocity(state, setpoint, params), params.v_max))
    v1, moved = _approach3(state.velocity, v_cmd, params.tau_v, params.a_max, dt)
    x, y, z = state.position
    return VehicleState((moved[0] + x, moved[1] + y, moved[2] + z), v1)


def _step_multicopter(
    state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams, wind: Vec3
) -> VehicleState:
    """On the ground with no climb asked it sits still (no drift in the wind, a fresh loop)."""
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


def _aim(setpoint: PositionSetpoint | HoldSetpoint, params: VehicleParams) -> Vec3:
    """The position the P loop aims at so that its output carries a position setpoint's
    feed-forward: ``kp (p_sp + v_ff / kp - p) = v_ff + kp (p_sp - p)`` [m]."""
    (x, y, z) = setpoint.position
    if isinstance(setpoint, HoldSetpoint) or setpoint.velocity == (0.0, 0.0, 0.0):
        return _vec3(setpoint.position)
    vx, vy, vz = setpoint.velocity
    k_xy, k_z = _gains(params)
    return (x + vx / k_xy, y + vy / k_xy, z + vz / k_z)


def _position_loop(p: Vec3, p_sp: Vec3, params: VehicleParams) -> Vec3:
    """P position loop: ``sat_{v_max_pos}(kp (p_sp - p))`` [m/s]."""
    k_xy, k_z = _gains(params)
    u = (k_xy * (p_sp[0] - p[0]), k_xy * (p_sp[1] - p[1]), k_z * (p_sp[2] - p[2]))
    return _vec3(clip_norm(u, params.v_max_pos))


def _approach3(x0: Vec3, xt: Vec3, tau: float, rate_max: float, dt: float) -> tuple[Vec3, Vec3]:
    """Exact ``(x, integral of x)`` of ``x_dot = sat_{rate_max}((xt - x) / tau)`` over ``dt``,
    ``xt`` fixed: a saturated ramp, then the exponential."""
    e = [b - a for a, b in zip(x0, xt, strict=True)]
    n = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    if n == 0.0:
        return _vec3(x0), _vec3([a * dt for a in x0])
    s, integral, t_left = x0, (0.0, 0.0, 0.0), dt
    if n > rate_max * tau:
        t_ramp = min((n - rate_max * tau) / rate_max, dt)
        half = 0.5 * rate_max * t_ramp * t_ramp
        u = [c / n for c in e]
        s = _vec3([a + rate_max * t_ramp * uc for a, uc in zip(x0, u, strict=True)])
        integral = _vec3([a * t_ramp + half * uc for a, uc in zip(x0, u, strict=True)])
        t_left = dt - t_ramp
        if t_left <= 0.0:
            return s, integral
    decay = math.exp(-t_left / tau)
    c = [b - a for a, b in zip(s, xt, strict=True)]
    x = [b - ci * decay for b, ci in zip(xt, c, strict=True)]
    moved = [
        i + b * t_left - ci * tau * (1.0 - decay) for i, b, ci in zip(integral, xt, c, strict=True)
    ]
    return _vec3(x), _vec3(moved)


def _clamp_ground(state: VehicleState) -> VehicleState:
    x, y, z = state.position
    if z >= GROUND_Z:
        return state
    vx, vy, vz = state.velocity
    return VehicleState((x, y, GROUND_Z), (vx, vy, max(vz, 0.0)))


def _vec3(v: tuple[float, ...] | list[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
