"""``circumnav status``: the live cloud table (Table I) and which processes are alive.

A fleet is secured by default, so ``status`` logs in as the run's read-only ``observer``: given
a run folder (or its ``config.toml``) it takes the run's config and ``secrets/`` from there.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

from agent.core.row import CloudRow
from deploy.base import wire, zenoh_runtime
from deploy.base.config import DeployConfig
from deploy.base.session import client_config, open_session


class StatusError(Exception):
    """No answer could be asked for: one line saying why and what to give."""


def resolve(target: str | None, secrets: str | None) -> tuple[str | None, Path | None]:
    """(config file, secrets folder) of ``circumnav status TARGET [--secrets DIR]``: a run
    folder means its ``config.toml`` and ``secrets/``, a ``config.toml`` beside a
    ``secrets/`` that folder; ``--secrets`` always wins."""
    given = Path(secrets) if secrets else None
    if target is None:
        return None, given
    path = Path(target)
    if path.is_dir():
        if not (path / "config.toml").is_file():
            raise StatusError(f"status: {path} is not a run folder (it has no config.toml)")
        path = path / "config.toml"
    found = path.parent / "secrets"
    return str(path), given or (found if (found / "credentials.json").is_file() else None)


def collect(cfg: DeployConfig, timeout: float = 2.0, secrets: Path | None = None) -> dict[str, Any]:
    """Every row from the cloud and every process from Zenoh liveliness; a secured fleet needs
    its run's ``secrets`` (the read-only ``observer`` identity).  :class:`StatusError` when no
    session opens."""
    import zenoh

    from deploy.base.security import OBSERVER, router_locator

    p, at = cfg.key_prefix, router_locator(cfg)
    rows: dict[int, CloudRow | None] = {}
    alive: list[str] = []
    zenoh_runtime.select(cfg.zenoh.runtime)
    try:
        conf = client_config([at], (secrets, OBSERVER))
    except (OSError, ValueError, KeyError) as exc:
        raise StatusError(f"status: --secrets {secrets}: no usable credentials ({exc})") from None
    try:
        session = open_session(conf, timeout)
    except zenoh.ZError:
        raise StatusError(_no_session(at, secrets)) from None
    with session as s:
        for reply in s.get(wire.row_key(p, "*"), timeout=timeout):
            if reply.ok is None:
                continue
            with contextlib.suppress(wire.WireError):  # junk: skipped
                msg = wire.decode(reply.ok.payload.to_bytes())
                if isinstance(msg, CloudRow | wire.NoRow):
                    rows[msg.agent] = msg if isinstance(msg, CloudRow) else None
        for reply in s.liveliness().get(wire.alive_key(p, "*", "*"), timeout=timeout):
            if reply.ok is not None:
                alive.append(str(reply.ok.key_expr).removeprefix(f"{p}/alive/"))
    return {"rows": rows, "alive": sorted(alive)}


def _no_session(at: str, secrets: Path | None) -> str:
    if secrets is None:
        return (
            f"status: no session with the router at {at} without credentials: a fleet is "
            "secured by default, give its run folder (circumnav status RUN) or --secrets "
            "RUN/secrets; or no fleet runs there"
        )
    return (
        f"status: no session with the router at {at} as the observer of {secrets}: is that "
        "run's fleet still running (each run has its own credentials)?"
    )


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
