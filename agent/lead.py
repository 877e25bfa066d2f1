"""The lead ``τ`` [s] and the gain an agent's shell applies to its velocity commands (8b): what
its vehicle's loop does to a command turning at the formation's rate ``ω* = κ (α + 2π/N)`` is
undone (pure; not the paper).  Why and how: docs/VEHICLES.md, "Holding D* on real dynamics".

τ cancels the phase of ``G(i ω*)``, the vehicle's motion over the command for its model's loop
``H(s)`` and setpoint mode, plus the links' fixed delays; the gain ``1 / (|G| √(1 + (τ ω*)²))``
makes it turn at ω*.  A first-order lag (the point models under velocity setpoints) is cancelled
exactly by its time constant, with gain 1.  ``vehicles.lag_compensation = "off"``: the delays
only, gain 1.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable

from deploy.base.config import DeployConfig

POSITION_GAIN = 1.0
"""The point models' position-loop gain K_p [1/s] (world.vehicle.VehicleParams.kp_pos); a
multicopter's is ``vehicles.multicopter.kp_xy`` (PX4's MPC_XY_P)."""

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


def position_gain(cfg: DeployConfig, agent: int) -> float:
    """K_p [1/s]: the horizontal position-loop gain of the vehicle's model."""
    multicopter = cfg.vehicles.model_of(agent) == "multicopter"
    return cfg.vehicles.multicopter.kp_xy if multicopter else POSITION_GAIN


def flown(cfg: DeployConfig, agent: int) -> Response:
    """G(s): the vehicle's motion over the commanded velocity u: ``H`` under "velocity",
    ``(s + K_p) H / (s + K_p H)`` under "position_velocity" (PX4's ``v_sp = v_ff + K_p (p_goal
    - p)``), ``K_p H e^{-sΔ/2} / (s + K_p H)`` under "position" (the goal moved every Δ)."""
    h, kp, mode = velocity_loop(cfg, agent), position_gain(cfg, agent), cfg.setpoint_mode(agent)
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


def matched_lead(g: Response, omega: float) -> float:
    """τ [s] with ``atan(τ ω) = -arg G(i ω)`` (0 for ω <= 0): the lead's turn cancels the phase."""
    if not omega > 0.0:
        return 0.0
    return math.tan(-cmath.phase(g(1j * omega))) / omega


def matched_gain(g: Response, omega: float, lead: float) -> float:
    """``1 / (|G(i ω)| √(1 + (lead ω)²))``: what undoes the speed-up of the loop's gain and of
    the lead ``lead`` [s], so that the vehicle turns at ω [rad/s] (1 for ω <= 0)."""
    if not omega > 0.0:
        return 1.0
    return 1.0 / (abs(g(1j * omega)) * math.hypot(1.0, lead * omega))


def _first_order(cfg: DeployConfig, agent: int) -> bool:
    """A point model under velocity setpoints: its lag is cancelled exactly by ``τ_v`` (or 0)."""
    return cfg.setpoint_mode(agent) == "velocity" and cfg.vehicles.model_of(agent) != "multicopter"


def command_lead(cfg: DeployConfig, agent: int) -> float:
    """The lead [s] of agent ``agent``'s velocity commands (module docstring)."""
    delays = cfg.links.command.delay_s + cfg.links.mavlink.delay_s
    if cfg.vehicles.lag_compensation == "off":
        return delays
    if _first_order(cfg, agent):  # exact at every rate
        lag = cfg.vehicles.tau_v_s if cfg.vehicles.model_of(agent) == "second_order" else 0.0
        return lag + delays
    return matched_lead(flown(cfg, agent), steady_rate(cfg)) + delays


def command_gain(cfg: DeployConfig, agent: int) -> float:
    """The factor on agent ``agent``'s velocity commands (module docstring): 1 for
    ``lag_compensation = "off"`` and for the point models under velocity setpoints."""
    if cfg.vehicles.lag_compensation == "off" or _first_order(cfg, agent):
        return 1.0
    return matched_gain(flown(cfg, agent), steady_rate(cfg), command_lead(cfg, agent))
