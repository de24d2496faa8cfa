"""One config field as data, and whether and how a value fits it.

Why a module of its own: ``roser_lib.config`` declares the fields (sections as dataclasses, each
field with its meaning and its valid values); this is what every field's check shares, whatever the
field: its annotation and range as a :class:`FieldSpec`, :func:`type_error` and
:func:`range_error` (the messages :func:`roser_lib.config.validate` raises), and
:func:`parse_value`, the conversion of a ``--set`` string or a JSON value to the field's type.
Nothing here knows the config's sections; ``roser_lib.config.FIELDS`` holds one spec per field.
"""
from __future__ import annotations

import math
import re
import typing
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class FieldSpec:
    """One config field: its dotted name, annotation, default, one-line meaning and valid values."""

    key: str
    type: Any
    default: Any
    help: str
    valid: str | tuple | None
    hashed: bool

    @property
    def allows_none(self) -> bool:
        return type(None) in typing.get_args(self.type)

    @property
    def base(self) -> Any:
        """The annotation without ``| None`` (``int``, ``float``, ``str``, ``bool``, ``tuple[...]``)."""
        args = [a for a in typing.get_args(self.type) if a is not type(None)]
        return args[0] if self.allows_none else self.type

    @property
    def type_name(self) -> str:
        base = self.base
        name = "tuple[float, float]" if typing.get_origin(base) is tuple else base.__name__
        return name + (" | None" if self.allows_none else "")

    @property
    def valid_text(self) -> str:
        if isinstance(self.valid, tuple):
            text = "one of " + ", ".join(self.valid)
        else:
            text = self.valid or ""
        if self.allows_none:
            text = f"{text} or None" if text else "None allowed"
        return text


_INTERVAL = re.compile(r"^([\[(])\s*(-?inf|[-+0-9.e]+)\s*,\s*(-?inf|[-+0-9.e]+)\s*([\])])$")
_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def is_real(v: Any) -> bool:
    """A number, bools excluded (``True`` is an ``int`` to Python, not a valid width)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def type_error(spec: FieldSpec, value: Any) -> str | None:
    """Why ``value`` does not fit ``spec``'s annotation (None when it fits)."""
    if value is None:
        return None if spec.allows_none else f"{spec.key}=None: expected {spec.type_name}"
    base = spec.base
    if typing.get_origin(base) is tuple:
        ok = isinstance(value, tuple) and len(value) == 2 and all(is_real(v) for v in value)
    elif base is bool:
        ok = isinstance(value, bool)
    elif base is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif base is float:
        ok = is_real(value)
    else:
        ok = isinstance(value, base)
    return None if ok else f"{spec.key}={value!r}: expected {spec.type_name}, got {type(value).__name__}"


def range_error(spec: FieldSpec, value: Any) -> str | None:
    """Why ``value`` is outside ``spec.valid`` (None when inside, or when the field has no range)."""
    if value is None:
        return None
    if isinstance(spec.valid, tuple):
        if value not in spec.valid:
            return f"{spec.key}={value!r} is not valid; choose one of {', '.join(map(repr, spec.valid))}"
        return None
    values = value if isinstance(value, tuple) else (value,)
    if any(isinstance(v, float) and not math.isfinite(v) for v in values) and spec.valid is None:
        return f"{spec.key}={value!r} must be finite"
    if spec.valid is None or not is_real(values[0]):
        return None
    lo_b, lo, hi, hi_b = _INTERVAL.match(spec.valid).groups()  # type: ignore[union-attr]
    lo, hi = float(lo), float(hi)
    for v in values:
        ok = (lo <= v if lo_b == "[" else lo < v) and (v <= hi if hi_b == "]" else v < hi)
        if not ok:  # also catches NaN, which fails every comparison
            return f"{spec.key}={value!r} is out of range: valid {spec.valid_text}"
    return None


def parse_value(spec: FieldSpec, value: Any) -> Any:
    """Convert ``value`` (a CLI string, a JSON value, a Python value) to ``spec``'s type.

    Strings are parsed ("1e5" into an int field is 100000, "none" is None where allowed); an
    integral float into an int field becomes an int, an int into a float field a float, a list
    into a tuple field a tuple. Anything that does not fit raises a ValueError naming the field,
    the value and the expected type (``agent.batch_size='abc': expected int``).
    """
    base, what = spec.base, f"{spec.key}={value!r}: expected {spec.type_name}"
    if isinstance(value, str) and base is not str:
        low = value.strip().lower()
        if low in ("none", "null"):
            if not spec.allows_none:
                raise ValueError(what)
            return None
        if base is bool:
            if low not in _TRUE + _FALSE:
                raise ValueError(f"{what} (true or false)")
            return low in _TRUE
        if typing.get_origin(base) is tuple:
            parts = [p for p in value.strip().strip("()[]").split(",") if p.strip()]
            try:
                value = tuple(float(p) for p in parts)
            except ValueError:
                raise ValueError(f"{what} such as 0.9,0.999") from None
        else:
            try:
                value = float(value)
            except ValueError:
                raise ValueError(what) from None
    if base is int and isinstance(value, float):
        if not value.is_integer():
            raise ValueError(f"{what}, got the non-integer {value!r}")
        return int(value)
    if base is float and is_real(value):
        return float(value)
    if typing.get_origin(base) is tuple and isinstance(value, (list, tuple)):
        return tuple(float(v) if is_real(v) else v for v in value)
    return value
