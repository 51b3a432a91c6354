"""Checks of arguments that several subpackages take (sizes, lengths, counts)."""

from __future__ import annotations


def check_positive_int(name: str, value: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.")


def check_positive_ints(**values: int) -> None:
    """:func:`check_positive_int` of each ``name=value``, in order."""
    for name, value in values.items():
        check_positive_int(name, value)
