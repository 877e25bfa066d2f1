"""Zenoh's own latency controls on the fleet's hot paths, chosen once (``zenoh.qos``).

Three streams are on every pose's way to its setpoint or on every cloud access: poses (world
-> agents), velocity commands (agents -> radios) and the access channel (agent <-> cloud, both
directions).  Their publishers are declared here, so every process sets them alike:

* ``express``: each message is sent at once rather than held to be batched with others;
* ``priority``: Zenoh's priority of those publishers (its queues serve higher ones first, so
  telemetry, events and metrics, left at Zenoh's default ``data``, never delay them);
* congestion control: poses ``DROP`` with ``drop_poses`` (a pose superseded by the next one is
  not worth blocking the world for), commands and accesses ``BLOCK`` (never lost in a queue).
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
