"""Command-line overrides of a TOML tree: ``--set fleet.kappa=0.3`` parsed and applied to the
raw table before the typed loader checks it (so a bad value is reported like one in the file).
"""

from __future__ import annotations

import itertools
import re
import tomllib
from typing import Any

from deploy.base.typed_config import ConfigError, fail, join_key


def parse_override(text: str) -> tuple[str, str]:
    """``"fleet.kappa=0.3"`` -> ``("fleet.kappa", "0.3")``, for command-line ``--set``."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r}: expected KEY=VALUE, e.g. fleet.kappa=0.3")
    return key.strip(), value.strip()


def _override_value(text: str) -> Any:
    """TOML value syntax; text that is not a TOML value is taken as a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


_SEGMENT = re.compile(r"([A-Za-z0-9_-]+)((?:\[\d+\])*)")


def apply_override(raw: dict[str, Any], dotted: str, text: str) -> None:
    """Set the dotted key ``dotted`` (``fleet.kappa``, ``radios[0].agents``) of the raw TOML
    tree ``raw`` to the TOML value ``text`` (text that is no TOML value: a bare string)."""
    path: list[str | int] = []
    for part in dotted.split("."):
        m = _SEGMENT.fullmatch(part)
        if m is None:
            message = f"override {dotted!r}: expected a dotted key like fleet.kappa"
            raise ConfigError(message, dotted)
        path.append(m.group(1))
        path.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    node: Any = raw
    where = ""
    for seg, nxt in itertools.pairwise(path):
        if isinstance(seg, str):
            if not isinstance(node, dict):
                raise fail(where, node, f"a table (override {dotted})")
            node = node.setdefault(seg, {} if isinstance(nxt, str) else [])
            where = join_key(where, seg)
        else:
            if not isinstance(node, list) or seg >= len(node):
                size = len(node) if isinstance(node, list) else 0
                index = f"an index into {where}, which has {size} entries in the file"
                raise ConfigError(f"override {dotted}: expected {index}", dotted)
            node = node[seg]
            where = f"{where}[{seg}]"
    last = path[-1]
    if isinstance(last, int) or not isinstance(node, dict):
        raise fail(where, node, f"a table (override {dotted})")
    node[last] = _override_value(text)
