"""Zenoh's latency controls on the fleet's hot paths, chosen once (``zenoh.qos``).

The publishers of poses, velocity commands and the access channel are declared here, so every
process sets them alike: ``express``, ``priority`` (above the default ``data`` of telemetry,
events and metrics), and congestion control ``DROP`` for poses with ``drop_poses`` (the next
pose supersedes one), ``BLOCK`` for commands and accesses.
"""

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
