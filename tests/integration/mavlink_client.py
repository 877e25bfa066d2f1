"""A MAVLink 2 ground-station connection for the tests that talk to emulated vehicles."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import Any

from pymavlink import mavutil


@contextlib.contextmanager
def mavlink2_client(port: int) -> Iterator[Any]:
    """A mavutil ``udpout`` connection speaking MAVLink 2; restores mavutil's dialect after."""
    old_env, old_dialect = os.environ.get("MAVLINK20"), mavutil.current_dialect
    os.environ["MAVLINK20"] = "1"
    conn = None
    try:
        conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190, dialect="common"
        )
        yield conn
    finally:
        if conn is not None:
            conn.close()
        if old_env is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = old_env
        mavutil.set_dialect(old_dialect)
