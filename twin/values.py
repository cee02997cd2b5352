"""One value of a request checked at the twin's edge: a number, a whole number, a setting's value
against its spec; and how a user's input is quoted in the error that refuses it."""

from __future__ import annotations

import math
from typing import Any

from twin.catalog import SettingSpec
from twin.errors import ValidationError


def whole_number(value: Any) -> int | None:
    """``value`` as an int if it is a whole number as JSON Schema's ``integer`` means it (267 and
    267.0 alike; not true, not "267", not 267.5, not inf); else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if isinstance(value, float):
        return int(value) if math.isfinite(value) and value.is_integer() else None
    return value


def finite_number(field_name: str, value: Any) -> float:
    """``value`` as a finite float.

    Raises:
        ValidationError: not a number (bools and strings are not numbers), not finite, or an
            integer too large for a float.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValidationError(field_name, f"must be a number, got {type(value).__name__} {short_repr(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise ValidationError(field_name, "must be finite, got an integer too large for a float") from None
    if not math.isfinite(number):
        raise ValidationError(field_name, f"must be finite, got {number}")
    return number


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, for error messages about user input."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def check_value(field_name: str, value: Any, spec: SettingSpec) -> float:
    """Check one number against its spec; return it as float.

    Raises:
        ValidationError: wrong type, not finite or outside ``[minimum, maximum]``.
    """
    if spec.kind == "bool":
        if isinstance(value, bool) or value in (0, 1):
            return float(value)
        raise ValidationError(field_name, f"must be true/false (or 1/0), got {short_repr(value)}")
    number = finite_number(field_name, value)
    if not spec.minimum <= number <= spec.maximum:
        unit = "" if spec.unit == "1" else f" {spec.unit}"  # a dimensionless factor: no unit shown
        raise ValidationError(field_name, f"{number:g}{unit} is outside [{spec.minimum:g}, {spec.maximum:g}]{unit}")
    return number


def in_range(value: Any, spec: SettingSpec) -> bool:
    """Whether ``value`` is a number inside ``spec``'s range (no error either way: an integer too
    large for a float, NaN and inf are simply not inside)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return spec.minimum <= value <= spec.maximum  # exact for any int; False for NaN
