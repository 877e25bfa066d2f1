"""Frame conversion and PX4 mode encoding for the emulated MAVLink vehicles (pure).

World ENU (x east, y north, z up) <-> MAVLink LOCAL_NED (x north, y east, z down): the map
``(a, b, c) -> (b, a, -c)`` is its own inverse.  PX4 packs its mode as ``custom_mode =
main << 16 | sub << 24``.  The constants mirror MAVLink's common dialect so this module needs
no transport import; the unit tests cross-check them."""

from __future__ import annotations

from radio.px4 import Px4MainMode

# MAV_MODE_FLAG bits (MAVLink common).
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

_AUTO_FLAGS = (
    MAV_MODE_FLAG_AUTO_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED
)
_MANUAL_FLAGS = MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED

# Flags PX4 adds to base_mode per main mode (commander's get_mavlink_mode_state).
_MODE_FLAGS: dict[int, int] = {
    Px4MainMode.MANUAL: _MANUAL_FLAGS,
    Px4MainMode.ALTCTL: _MANUAL_FLAGS,
    Px4MainMode.POSCTL: _MANUAL_FLAGS | MAV_MODE_FLAG_GUIDED_ENABLED,
    Px4MainMode.AUTO: _AUTO_FLAGS,
    Px4MainMode.ACRO: MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    Px4MainMode.OFFBOARD: _AUTO_FLAGS,
    Px4MainMode.STABILIZED: _MANUAL_FLAGS,
    Px4MainMode.RATTITUDE: MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
}


def encode_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4 ``custom_mode`` word: ``main_mode << 16 | sub_mode << 24`` (each a uint8)."""
    if not (0 <= main_mode <= 0xFF and 0 <= sub_mode <= 0xFF):
        raise ValueError(f"PX4 main/sub mode must be uint8, got {main_mode}/{sub_mode}")
    return (main_mode << 16) | (sub_mode << 24)


def encode_base_mode(armed: bool, main_mode: int) -> int:
    """HEARTBEAT ``base_mode`` as PX4 sets it for ``main_mode`` and the arming state."""
    flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _MODE_FLAGS.get(main_mode, 0)
    if armed:
        flags |= MAV_MODE_FLAG_SAFETY_ARMED
    return flags
