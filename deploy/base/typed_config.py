"""A typed TOML schema: frozen dataclasses whose fields say what they take, one generic loader
that checks them, command-line overrides of a raw TOML tree (``--set fleet.kappa=0.3``, applied
before the loader checks it, so a bad value is reported like one in the file), and a writer that
turns a loaded tree back into TOML.

A field's type says what TOML value it takes (scalars, ``Literal``, arrays ``tuple[X, ...]``,
fixed-length tuples, a nested dataclass for a table, ``tuple[Dataclass, ...]`` for an array of
tables, ``Mapping[str, float]``, ``X | None``); :func:`setting` adds value checks.  Failures
raise :class:`ConfigError` naming the dotted key, the value and what was expected, e.g.
``fleet.kappa = -1.0: expected a number > 0``; a class's ``_issues`` yields cross-field ones.
The deployment's own schema is :mod:`deploy.base.config`.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import math
import re
import tomllib
import types
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, get_type_hints

C = TypeVar("C")


class ConfigError(ValueError):
    """A configuration value (file, override or default) is unknown, mistyped or out of range."""

    def __init__(self, message: str, key: str | None = None) -> None:
        super().__init__(message)
        self.key = key


# --------------------------------------------------------------------------- checks and fields


@dataclass(frozen=True, slots=True)
class Check:
    """A value check; ``condition`` completes the type's noun, e.g. ``" > 0"``."""

    ok: Callable[[Any], bool]
    condition: str


@dataclass(frozen=True, slots=True)
class Issue:
    """A cross-field problem; ``key`` is relative to the table whose ``_issues`` found it."""

    key: str
    value: Any
    expected: str


def gt(bound: float) -> Check:
    return Check(lambda v: v > bound, f" > {bound}")


def ge(bound: float) -> Check:
    return Check(lambda v: v >= bound, f" >= {bound}")


def lt(bound: float) -> Check:
    return Check(lambda v: v < bound, f" < {bound}")


def between(lo: float, hi: float) -> Check:
    return Check(lambda v: lo <= v <= hi, f" in [{lo}, {hi}]")


def matches(pattern: str, what: str) -> Check:
    rx = re.compile(pattern)
    return Check(lambda v: rx.fullmatch(v) is not None, f" {what}")


NAME = matches(r"[A-Za-z0-9_-]+", "of letters, digits, '_' or '-'")
PROBABILITY = between(0, 1)


def setting(
    default: Any = dataclasses.MISSING,
    *,
    check: tuple[Check, ...] = (),
    each: tuple[Check, ...] = (),
    factory: Callable[[], Any] | None = None,
) -> Any:
    """A schema field: ``check`` tests the whole value, ``each`` every item of an array."""
    meta = {"check": check, "each": each}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


# --------------------------------------------------------------------------- generic loader


_hints: Callable[[Any], dict[str, Any]] = functools.cache(get_type_hints)


def _strip_optional(tp: Any) -> Any:
    if get_origin(tp) in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        return args[0] if len(args) == 1 else tp
    return tp


def _array_item(tp: Any) -> Any:
    """X of an array type ``tuple[X, ...]``, else None."""
    args = get_args(tp)
    return args[0] if get_origin(tp) is tuple and len(args) == 2 and args[1] is ... else None


def _noun(tp: Any, plural: bool = False) -> str:
    """What a value of type ``tp`` is called in error messages."""
    tp = _strip_optional(tp)
    origin, args = get_origin(tp), get_args(tp)
    simple = {
        bool: ("a boolean", "booleans"),
        int: ("an integer", "integers"),
        float: ("a number", "numbers"),
        str: ("a string", "strings"),
    }
    if tp in simple:
        return simple[tp][plural]
    if origin is Literal:
        return "one of " + ", ".join(_toml_value(a) for a in args)
    if dataclasses.is_dataclass(tp):
        return "tables" if plural else "a table"
    if _array_item(tp) is not None:
        return ("arrays of " if plural else "an array of ") + _noun(args[0], plural=True)
    if origin is tuple:
        kind = "arrays" if plural else "an array"
        return f"{kind} of {len(args)} {_noun(args[0], plural=True)}"
    if origin is Mapping:
        return "tables" if plural else f"a table of {_noun(args[1], plural=True)}"
    raise TypeError(f"unsupported schema type {tp!r}")


def join_key(prefix: str, name: str) -> str:
    key = name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else _toml_value(name)
    return f"{prefix}.{key}" if prefix else key


def fail(key: str, value: Any, expected: str) -> ConfigError:
    return ConfigError(f"{key} = {_toml_value(value)}: expected {expected}", key)


def _convert(raw: Any, tp: Any, key: str) -> Any:
    """The TOML value ``raw`` as a value of schema type ``tp`` (type checks only)."""
    tp = _strip_optional(tp)
    origin, args = get_origin(tp), get_args(tp)
    is_num = isinstance(raw, int | float) and not isinstance(raw, bool)
    if tp is bool and isinstance(raw, bool):
        return raw
    if tp is int and is_num and isinstance(raw, int):
        return raw
    if tp is float and is_num and math.isfinite(raw):
        return float(raw)
    if tp is str and isinstance(raw, str):
        return raw
    if origin is Literal and any(raw == a and type(raw) is type(a) for a in args):
        return raw
    if dataclasses.is_dataclass(tp) and isinstance(raw, dict):
        return build(tp, raw, key)  # type: ignore[arg-type]
    if origin is tuple and isinstance(raw, list):
        if _array_item(tp) is not None:
            return tuple(_convert(x, args[0], f"{key}[{i}]") for i, x in enumerate(raw))
        if len(raw) == len(args):
            pairs = enumerate(zip(raw, args, strict=True))
            return tuple(_convert(x, a, f"{key}[{i}]") for i, (x, a) in pairs)
    if origin is Mapping and isinstance(raw, dict):
        return types.MappingProxyType(
            {k: _convert(v, args[1], join_key(key, k)) for k, v in raw.items()}
        )
    if tp is float and is_num:
        raise fail(key, raw, "a finite number")
    raise fail(key, raw, _noun(tp))


def _checked(raw: Any, f: dataclasses.Field[Any], tp: Any, key: str) -> Any:
    value = _convert(raw, tp, key)
    for chk in f.metadata.get("check", ()):
        if not chk.ok(value):
            raise fail(key, raw, _noun(tp) + chk.condition)
    item_tp = get_args(_strip_optional(tp))[0] if f.metadata.get("each") else None
    for chk in f.metadata.get("each", ()):
        for i, item in enumerate(value):
            if not chk.ok(item):
                raise fail(f"{key}[{i}]", raw[i], _noun(item_tp) + chk.condition)
    return value


def build(cls: type[C], raw: Mapping[str, Any], prefix: str = "") -> C:
    """An instance of schema class ``cls`` from the TOML table ``raw`` at dotted key ``prefix``."""
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for name, value in raw.items():
        if name not in fields:
            known = f"a key known in {prefix or 'the top level'}: {', '.join(fields)}"
            raise fail(join_key(prefix, name), value, known)
    kwargs = {}
    for name, f in fields.items():
        key = join_key(prefix, name)
        if name in raw:
            kwargs[name] = _checked(raw[name], f, _hints(cls)[name], key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{key} is missing: expected {_noun(_hints(cls)[name])}", key)
    obj = cls(**kwargs)
    for issue in getattr(obj, "_issues", lambda: ())():
        raise fail(f"{prefix}.{issue.key}" if prefix else issue.key, issue.value, issue.expected)
    return obj


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[str, str]:
    """``"fleet.kappa=0.3"`` -> ``("fleet.kappa", "0.3")``, for command-line ``--set``."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r}: expected KEY=VALUE, e.g. fleet.kappa=0.3")
    return key.strip(), value.strip()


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
    try:
        node[last] = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        node[last] = text


# --------------------------------------------------------------------------- TOML writer


def _toml_str(s: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's, and DEL must be escaped too."""
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007F")


def _toml_value(v: Any) -> str:
    """``v`` as a TOML value (inline tables for mappings)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return _toml_str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        items = ", ".join(f"{join_key('', k)} = {_toml_value(x)}" for k, x in v.items())
        return "{ " + items + " }" if items else "{}"
    return _toml_str(str(v))


def dump_table(obj: Any, prefix: str, out: list[str]) -> None:
    hints = _hints(type(obj))
    subtables: list[tuple[str, Any]] = []
    arrays: list[tuple[str, Any]] = []
    for f in dataclasses.fields(obj):
        value, tp = getattr(obj, f.name), _strip_optional(hints[f.name])
        if value is None:
            continue
        if dataclasses.is_dataclass(tp) or get_origin(tp) is Mapping:
            subtables.append((f.name, value))
        elif dataclasses.is_dataclass(_array_item(tp)):
            arrays.append((f.name, value))
        else:
            out.append(f"{join_key('', f.name)} = {_toml_value(value)}")
    for name, value in subtables:
        path = join_key(prefix, name)
        out.extend(("", f"[{path}]"))
        if isinstance(value, Mapping):
            out.extend(f"{join_key('', k)} = {_toml_value(x)}" for k, x in value.items())
        else:
            dump_table(value, path, out)
    for name, items in arrays:
        path = join_key(prefix, name)
        for item in items:
            out.extend(("", f"[[{path}]]"))
            dump_table(item, path, out)
