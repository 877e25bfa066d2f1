"""Emulated vehicle dynamics: planar + altitude point models stepped at a fixed step (pure).

All vectors are in the world frame, ENU-planar: x east [m], y north [m], z up [m]; velocities
[m/s]. Nothing here reads a clock or touches I/O: the caller passes the step ``dt`` and the
setpoint, python-control style ``step(state, setpoint, dt, params) -> state``.

Models (chosen by ``VehicleParams.model``):

* ``"single_integrator"``: the paper's eq. (4), ``y_dot = u``: the velocity equals the commanded
  velocity instantly. No speed limit is applied to a velocity setpoint (eq. (4) has none).
* ``"second_order"``: a quadrotor-like velocity loop, ``v_dot = sat_{a_max}((v_cmd - v) / tau_v)``
  (first-order response with time constant ``tau_v``, acceleration norm limited to ``a_max``),
  the command norm limited to ``v_max``.

Setpoints (what the flight controller is asked to track):

* :class:`VelocitySetpoint`: velocity command [m/s].
* :class:`PositionSetpoint`: a P position loop, like PX4's position controller, turns it into a
  velocity command ``sat_{v_max_pos}(kp_pos * (p_sp - p))``.
* :class:`HoldSetpoint`: the same P loop on the position latched when the hold began.
* :class:`LandSetpoint`: the P loop holds the latched x, y while z descends at ``land_speed``
  down to z = 0, then the vehicle stops.
* :class:`IdleSetpoint`: motors off (disarmed): the vehicle stays where it is, velocity zero
  (falling is not modelled).

Both models keep z >= 0 (the ground): a step that would end below it ends at z = 0 with the
downward velocity removed.

Integration (both exact for a command held constant over the step, i.e. zero-order hold):

* ``single_integrator``: velocity setpoint ``p += v dt`` (exact). Position-type setpoints are
  integrated exactly as the closed loop ``p_dot = sat(kp (p_sp - p))``: a constant-speed leg
  while the loop saturates, then the exponential ``p_sp + (p - p_sp) exp(-kp t)``.
* ``second_order``: the velocity loop is integrated exactly over the step with ``v_cmd`` held:
  while ``|v_cmd - v| > a_max tau_v`` the acceleration is ``a_max`` along ``v_cmd - v`` (a
  straight-line ramp, the direction does not change), then the exact exponential
  ``v_cmd + (v - v_cmd) exp(-t / tau_v)``; the position gets the exact integral of that
  velocity. The position loop (for position-type setpoints) is sampled once per step, so the
  cascade is exact only up to that zero-order hold of the outer loop.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

Vec3 = tuple[float, float, float]

MODELS = ("single_integrator", "second_order")

_MAY_BE_INFINITE = frozenset({"a_max", "v_max", "v_max_pos"})

GROUND_Z = 0.0
"""Height of the ground [m; world frame, z up]."""


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Kinematic state of one vehicle.

    Attributes:
        position: [m; world ENU].
        velocity: [m/s; world ENU].
    """

    position: Vec3
    velocity: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Parameters of a vehicle model; unknown or out-of-range values raise ``ValueError``.

    Attributes:
        model: one of :data:`MODELS`.
        tau_v: velocity-loop time constant [s] (second_order).
        a_max: acceleration norm limit [m/s^2] (second_order; ``inf`` = none).
        v_max: speed limit on the velocity command [m/s] (second_order; ``inf`` = none).
        kp_pos: position-loop gain [1/s] (both models).
        v_max_pos: speed limit of the position loop [m/s] (both models; ``inf`` = none).
        land_speed: descent speed while landing [m/s] (both models).
    """

    model: str = "single_integrator"
    tau_v: float = 0.15
    a_max: float = 4.0
    v_max: float = 5.0
    kp_pos: float = 1.0
    v_max_pos: float = 2.0
    land_speed: float = 0.5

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
    return VehicleParams(**values)  # type: ignore[arg-type]


@dataclass(frozen=True, slots=True)
class VelocitySetpoint:
    """Track this velocity [m/s; world ENU]."""

    velocity: Vec3


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """Fly to this position [m; world ENU] through the P position loop."""

    position: Vec3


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


def step(state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams) -> VehicleState:
    """Advance ``state`` by ``dt`` [s] while tracking ``setpoint`` (held over the step)."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    if isinstance(setpoint, IdleSetpoint):
        return VehicleState(state.position, (0.0, 0.0, 0.0))
    if params.model == "single_integrator":
        new = _step_single_integrator(state, setpoint, dt, params)
    else:
        new = _step_second_order(state, setpoint, dt, params)
    return _clamp_ground(new)


def command_velocity(state: VehicleState, setpoint: Setpoint, params: VehicleParams) -> Vec3:
    """Velocity command [m/s; world ENU] the outer loops produce for ``setpoint`` at ``state``.

    This is the input of the second-order velocity loop (before its ``v_max`` limit) and, for
    the single integrator, its velocity.
    """
    p = state.position
    if isinstance(setpoint, VelocitySetpoint):
        return _vec3(setpoint.velocity)
    if isinstance(setpoint, PositionSetpoint | HoldSetpoint):
        return _vec3(_position_loop(p, setpoint.position, params))
    if isinstance(setpoint, LandSetpoint):
        vx, vy = _position_loop(p[:2], setpoint.position_xy, params)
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
        return VehicleState(_vec3(_axpy(dt, v, p)), v)
    if isinstance(setpoint, PositionSetpoint | HoldSetpoint):
        p1, _ = _approach(p, setpoint.position, tau, params.v_max_pos, dt)
        return VehicleState(_vec3(p1), command_velocity(VehicleState(_vec3(p1)), setpoint, params))
    if isinstance(setpoint, LandSetpoint):
        xy1, _ = _approach(p[:2], setpoint.position_xy, tau, params.v_max_pos, dt)
        z1 = max(GROUND_Z, p[2] - params.land_speed * dt) if p[2] > GROUND_Z else p[2]
        p1 = (xy1[0], xy1[1], z1)
        return VehicleState(p1, command_velocity(VehicleState(p1), setpoint, params))
    raise TypeError(f"unknown setpoint {setpoint!r}")


def _step_second_order(
    state: VehicleState, setpoint: Setpoint, dt: float, params: VehicleParams
) -> VehicleState:
    if isinstance(setpoint, VelocitySetpoint):  # what the world steps 10,000 times a second
        v_cmd = _clip_norm3(_vec3(setpoint.velocity), params.v_max)
    else:
        v_cmd = _vec3(_clip_norm(command_velocity(state, setpoint, params), params.v_max))
    v1, v_integral = _approach3(state.velocity, v_cmd, params.tau_v, params.a_max, dt)
    x, y, z = state.position
    return VehicleState((v_integral[0] + x, v_integral[1] + y, v_integral[2] + z), v1)


def _position_loop(
    p: tuple[float, ...], p_sp: tuple[float, ...], params: VehicleParams
) -> tuple[float, ...]:
    """P position loop: ``sat_{v_max_pos}(kp_pos (p_sp - p))`` [m/s]."""
    u = tuple(params.kp_pos * (b - a) for a, b in zip(p, p_sp, strict=True))
    return _clip_norm(u, params.v_max_pos)


def _approach(
    x0: tuple[float, ...], xt: tuple[float, ...], tau: float, rate_max: float, dt: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Exact solution of ``x_dot = sat_{rate_max}((xt - x) / tau)`` over ``dt``, ``xt`` fixed.

    Returns ``(x(dt), integral of x over [0, dt])``. While ``|xt - x| > rate_max tau`` the rate
    is ``rate_max`` along the (fixed) direction of ``xt - x``; after that the approach is the
    exponential ``xt - e exp(-t / tau)``.
    """
    e0 = tuple(b - a for a, b in zip(x0, xt, strict=True))
    n = _norm(e0)
    if n == 0.0:
        return tuple(x0), tuple(a * dt for a in x0)
    x_s, integral, t_left = tuple(x0), tuple(0.0 for _ in x0), dt
    if n > rate_max * tau:
        u = tuple(c / n for c in e0)
        t_sat = (n - rate_max * tau) / rate_max
        t_ramp = min(t_sat, dt)
        x_s = tuple(a + rate_max * t_ramp * c for a, c in zip(x0, u, strict=True))
        integral = tuple(
            a * t_ramp + 0.5 * rate_max * t_ramp * t_ramp * c for a, c in zip(x0, u, strict=True)
        )
        t_left = dt - t_ramp
        if t_left <= 0.0:
            return x_s, integral
    decay = math.exp(-t_left / tau)
    e = tuple(b - a for a, b in zip(x_s, xt, strict=True))
    x1 = tuple(b - c * decay for b, c in zip(xt, e, strict=True))
    integral = tuple(
        i + b * t_left - c * tau * (1.0 - decay) for i, b, c in zip(integral, xt, e, strict=True)
    )
    return x1, integral


def _approach3(x0: Vec3, xt: Vec3, tau: float, rate_max: float, dt: float) -> tuple[Vec3, Vec3]:
    """:func:`_approach` for 3-vectors, unrolled: the same operations in the same order, so
    the same floats bit for bit (a unit test compares them); about four times cheaper, and it
    runs for every vehicle at every tick of the world (50 vehicles at 200 Hz)."""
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


def _norm(v: tuple[float, ...]) -> float:
    return math.sqrt(sum(c * c for c in v))


def _clip_norm(v: tuple[float, ...], limit: float) -> tuple[float, ...]:
    n = _norm(v)
    if n <= limit:
        return tuple(v)
    return tuple(c * limit / n for c in v)


def _clip_norm3(v: Vec3, limit: float) -> Vec3:
    """:func:`_clip_norm` for 3-vectors, unrolled (the same floats: a unit test compares)."""
    c0, c1, c2 = v
    n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
    if n <= limit:
        return v
    return (c0 * limit / n, c1 * limit / n, c2 * limit / n)


def _axpy(a: float, x: tuple[float, ...], y: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(a * xi + yi for xi, yi in zip(x, y, strict=True))


def _vec3(v: tuple[float, ...]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
