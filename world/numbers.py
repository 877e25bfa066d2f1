"""Validation of the world models' numeric parameters."""

from __future__ import annotations

import math


def check_number(
    owner: str, name: str, value: object, *, zero: bool = False, inf: bool = False
) -> None:
    """Raise ``ValueError`` naming ``owner.name`` unless ``value`` is a number > 0 (>= 0 with
    ``zero``), finite unless ``inf``."""
    if not (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and (value >= 0.0 if zero else value > 0.0)
        and (inf or math.isfinite(value))
    ):
        expected = (">= 0" if zero else "> 0") + (" (inf allowed)" if inf else " and finite")
        raise ValueError(f"{owner}.{name}: expected a number {expected}, got {value!r}")
