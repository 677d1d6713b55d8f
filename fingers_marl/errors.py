"""Errors that name the argument, the value given and what is allowed."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class FingersMarlError(ValueError):
    """Bad input to fingers-marl: a ValueError, so callers can catch either."""


def check_choice(argument: str, value: Any, allowed: Iterable[Any]) -> Any:
    """Return ``value`` if it is one of ``allowed``, else raise naming all three."""
    allowed = tuple(allowed)
    if value not in allowed:
        raise FingersMarlError(f"{argument}={value!r} is not allowed; choose one of {list(allowed)}")
    return value


def check_positive(argument: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` if it is a finite number > 0 (or >= 0), else raise naming it."""
    ok = value == value and abs(value) != float("inf") and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise FingersMarlError(f"{argument}={value!r} is not allowed; it must be a finite number {bound}")
    return value
