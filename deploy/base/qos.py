"""The publishers of the fleet's hot paths (poses, velocity commands, the access channel),
declared here so that every process sets Zenoh's latency controls alike (``zenoh.qos``,
:class:`deploy.base.config.QosSection`): a pose may be dropped (the next supersedes it), a
command or an access blocks."""

from __future__ import annotations

from typing import Any, Literal

from deploy.base.config import QosSection

Stream = Literal["pose", "command", "access"]


def publisher_options(stream: Stream, qos: QosSection) -> dict[str, Any]:
    """The keyword arguments of ``Session.declare_publisher`` for ``stream`` under ``qos``."""
    import zenoh

    drop = stream == "pose" and qos.drop_poses
    return {
        "express": qos.express,
        "priority": getattr(zenoh.Priority, qos.priority.upper()),
        "congestion_control": (
            zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK
        ),
    }


def declare_publisher(session: Any, key: str, stream: Stream, qos: QosSection) -> Any:
    """A publisher on ``key`` for one of the hot ``stream``s, with the fleet's ``qos``."""
    return session.declare_publisher(key, **publisher_options(stream, qos))
