"""The lead ``τ`` [s] an agent's shell passes to ``AgentCore.velocity(y, hold, lead)``: what its
vehicle's loop lags behind a command that turns at the formation's rate (pure; not the paper).

The law (8b) has no radial feedback: x̂ (9a) is re-anchored at each bearing assuming distance
D*, so a vehicle whose velocity lags the command's direction by a phase ψ drifts outward and the
orbit settles about 1.5 ψ D* too wide (docs/VEHICLES.md, "Holding D* on real dynamics").  The
core cancels a first-order lag τ by commanding ``u + τ du/dt`` (``du/dt = ω u⊥`` on the
circle), i.e. it turns u ahead by ``atan(τ ω)``.  This module picks τ so that the turn cancels
the phase of what lies between the command and the vehicle's motion, at the rate ``ω*`` the
vehicle turns at once the formation has converged (``ω* = κ (α + 2π/N)``, (8a) at
β = 2π/N):

* the vehicle's velocity loop ``H(s)``: 1 (single integrator), ``1 / (1 + τ_v s)`` (second
  order), PX4's PI loop with drag ``(s/τ + k_i) / (s² + (1/τ + drag) s + k_i)`` (multicopter;
  :mod:`world.multicopter`);
* the setpoints (``DeployConfig.setpoint_mode``): "velocity" flies ``H``; "position_velocity"
  (the radio integrates u into a goal sent with u fed forward, PX4's ``v_sp = v_ff + K_p (p_goal
  - p)``) flies ``(s + K_p) H / (s + K_p H)``; "position" (the goal alone, moved every
  ``Δ = 0.95 / setpoint_rate_hz``) flies ``K_p H e^{-sΔ/2} / (s + K_p H)``;
* the links' fixed delays (``links.command.delay_s + links.mavlink.delay_s``), added as a lead.

A first-order lag is cancelled at every rate, so the point models under velocity setpoints get
exactly ``τ_v`` (second order) or 0; the others are matched at ``ω*``, where the vehicle really
turns at ``ω* |G| √(1 + (τ ω*)²)`` (the gain of the loop and of the lead speed it up), solved by
fixed-point iteration.  ``vehicles.lag_compensation = "off"`` keeps the links' delays only.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable

from deploy.base.config import DeployConfig

POSITION_GAIN = 1.0
"""The vehicle's position-loop gain K_p [1/s] (world.vehicle.VehicleParams.kp_pos; PX4's
MPC_XY_P is 0.95)."""

Response = Callable[[complex], complex]


def velocity_loop(cfg: DeployConfig, agent: int) -> Response:
    """H(s): the velocity the vehicle flies over the one it is commanded (its model's loop)."""
    model = cfg.vehicles.model_of(agent)
    if model == "second_order":
        tau = cfg.vehicles.tau_v_s
        return lambda s: 1.0 / (1.0 + tau * s)
    if model == "multicopter":
        mc = cfg.vehicles.multicopter
        tau, ki, drag = mc.tau_xy_s, mc.ki_xy, mc.drag
        return lambda s: (s / tau + ki) / (s * s + (1.0 / tau + drag) * s + ki)
    return lambda s: 1.0 + 0j


def flown(cfg: DeployConfig, agent: int) -> Response:
    """G(s): the vehicle's motion over the commanded velocity u, for its setpoint mode."""
    h, kp, mode = velocity_loop(cfg, agent), POSITION_GAIN, cfg.setpoint_mode(agent)
    if mode == "position_velocity":
        return lambda s: (s + kp) * h(s) / (s + kp * h(s))
    if mode == "position":
        radio = next(r for r in cfg.radios if agent in r.agents)
        half = 0.5 * 0.95 / radio.setpoint_rate_hz  # the goal's mean age between advances
        return lambda s: kp * h(s) * cmath.exp(-s * half) / (s + kp * h(s))
    return h


def steady_rate(cfg: DeployConfig) -> float:
    """ω* = κ (α + 2π/N) [rad/s]: (8a) with every β at 2π/N."""
    f = cfg.fleet
    return f.kappa * (f.alpha + 2.0 * math.pi / f.n)


def matched_lead(g: Response, omega: float, iterations: int = 30) -> float:
    """τ [s] with ``atan(τ ω) = -arg G(i w)`` at the rate ``w = ω |G(i w)| √(1 + (τ ω)²)`` the
    vehicle then turns at (0 for ω <= 0)."""
    if not omega > 0.0:
        return 0.0
    tau, w = 0.0, omega
    for _ in range(iterations):
        gw = g(1j * w)
        tau = math.tan(-cmath.phase(gw)) / omega
        w = omega * abs(gw) * math.hypot(1.0, tau * omega)
    return tau


def command_lead(cfg: DeployConfig, agent: int) -> float:
    """The lead [s] of agent ``agent``'s velocity commands (module docstring)."""
    delays = cfg.links.command.delay_s + cfg.links.mavlink.delay_s
    if cfg.vehicles.lag_compensation == "off":
        return delays
    model, mode = cfg.vehicles.model_of(agent), cfg.setpoint_mode(agent)
    if mode == "velocity" and model != "multicopter":  # first order: exact at every rate
        lag = cfg.vehicles.tau_v_s if model == "second_order" else 0.0
        return lag + delays
    return matched_lead(flown(cfg, agent), steady_rate(cfg)) + delays
