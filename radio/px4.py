"""PX4's flight-mode numbers (``px4_custom_mode.h``); pure, with no pymavlink, so that the
world's pure modules can share them with the radio."""

from __future__ import annotations

from enum import IntEnum


class Px4MainMode(IntEnum):
    """PX4 ``PX4_CUSTOM_MAIN_MODE_*``."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class Px4AutoSubMode(IntEnum):
    """PX4 ``PX4_CUSTOM_SUB_MODE_AUTO_*`` (sub modes of main mode AUTO)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RTGS = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9


def mode_name(main_mode: int, sub_mode: int) -> str:
    """PX4's name of a mode (``"OFFBOARD"``, ``"AUTO_LOITER"``, ...); ``"UNKNOWN"`` for 0."""
    if main_mode == Px4MainMode.AUTO:
        known = sub_mode in Px4AutoSubMode.__members__.values()
        return f"AUTO_{Px4AutoSubMode(sub_mode).name if known else sub_mode}"
    if main_mode == 0:
        return "UNKNOWN"
    known = main_mode in Px4MainMode.__members__.values()
    return Px4MainMode(main_mode).name if known else f"MODE_{main_mode}"
