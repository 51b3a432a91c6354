"""The error of a refused loss argument, which a caller that took the argument from elsewhere (a
config's key) can say in its own names."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


class _OwnNames(dict):
    def __missing__(self, field: str) -> str:
        return field


class ArgumentError(ValueError):
    """``argument=value`` refused; ``template`` says why, with a ``{field}`` for each argument it
    names (and any other ``fields``, e.g. ``preset="preset 'rpc'"``).

    ``str(error)`` names each argument by itself; :meth:`message` by the caller's ``names`` (a
    recipe's config keys). A message that does not begin with the refused ``argument=`` begins
    with ``argument=value is not allowed:``.

    Examples:
        >>> error = ArgumentError("bound_weight", 2, "{bound_weight} must lie in [0, 1].")
        >>> str(error)
        'bound_weight=2 is not allowed: bound_weight must lie in [0, 1].'
        >>> error.message({"bound_weight": "algo.bound_weight"})
        'algo.bound_weight=2 is not allowed: algo.bound_weight must lie in [0, 1].'
    """

    def __init__(self, argument: str, value: Any, template: str, **fields: str) -> None:
        self.argument, self.value, self.template, self.fields = argument, value, template, fields
        super().__init__(self.message({}))

    def message(self, names: Mapping[str, str]) -> str:
        """The message with ``names`` (field -> name) for the fields they give."""
        names = _OwnNames({**self.fields, **names})
        text = self.template.format_map(names)
        head = names[self.argument]
        return text if text.startswith(f"{head}=") else f"{head}={self.value!r} is not allowed: {text}"
