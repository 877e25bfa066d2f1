"""``circumnav status``: the live cloud table (Table I) and which processes are alive."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from agent.core.row import CloudRow
from deploy.base import wire, zenoh_runtime
from deploy.base.config import DeployConfig
from deploy.base.session import client_config, open_session


def collect(cfg: DeployConfig, timeout: float = 2.0, secrets: Path | None = None) -> dict[str, Any]:
    """Every row from the cloud and every process from Zenoh liveliness; a secured fleet needs
    its run's ``secrets`` (the read-only ``observer`` identity)."""
    from deploy.base.security import router_locator

    p = cfg.key_prefix
    rows: dict[int, CloudRow | None] = {}
    alive: list[str] = []
    security = None if secrets is None else (secrets, "observer")
    zenoh_runtime.select(cfg.zenoh.runtime)
    with open_session(client_config([router_locator(cfg)], security), timeout) as s:
        for reply in s.get(wire.row_key(p, "*"), timeout=timeout):
            if reply.ok is None:
                continue
            try:
                msg = wire.decode(reply.ok.payload.to_bytes())
            except wire.WireError:
                continue
            if isinstance(msg, CloudRow):
                rows[msg.agent] = msg
            elif isinstance(msg, wire.NoRow):
                rows[msg.agent] = None
        for reply in s.liveliness().get(wire.alive_key(p, "*", "*"), timeout=timeout):
            if reply.ok is not None:
                alive.append(str(reply.ok.key_expr).removeprefix(f"{p}/alive/"))
    return {"rows": rows, "alive": sorted(alive)}


def format_status(cfg: DeployConfig, st: dict[str, Any]) -> str:
    lines = [
        f"fleet {cfg.fleet.name} (N = {cfg.fleet.n}) at {cfg.zenoh.router}",
        "",
        "cloud (Table I):",
        f"  {'i':>3s} {'tau [s]':>10s} {'phi_hat':>18s} {'omega [rad/s]':>14s} "
        f"{'tau_next [s]':>12s}",
    ]
    if not st["rows"]:
        lines.append("  (no answer from the cloud)")
    for i in range(1, cfg.fleet.n + 1):
        r = st["rows"].get(i, "missing")
        if not isinstance(r, CloudRow):
            lines.append(f"  {i:3d} " + ("(no reply)" if r == "missing" else "no row yet"))
            continue
        ang = math.degrees(math.atan2(r.phi_hat[1], r.phi_hat[0]))
        phi = f"({r.phi_hat[0]:+.3f}, {r.phi_hat[1]:+.3f})"
        lines.append(
            f"  {i:3d} {r.tau:10.3f} {phi:>18s} {r.omega:14.4f} {r.tau_next:12.3f}"
            f"   ∠φ̂ = {ang:7.2f}°"
        )
    lines += ["", "alive (Zenoh liveliness): " + (", ".join(st["alive"]) or "nothing")]
    return "\n".join(lines)
