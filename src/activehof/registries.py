"""A registry: named specs of one kind (planners, experiments, capture formats), in registration
order.

A :class:`Registry` is a dict (name -> spec) whose :meth:`~Registry.add` refuses a name given
twice and whose :meth:`~Registry.spec` names the registered ones when asked for another, so that
every extension point looks its parts up the same way and says the same thing when one is
missing.
"""

from __future__ import annotations

from typing import TypeVar

T = TypeVar("T")


class Registry(dict[str, T]):
    """Specs by name; ``what`` names their kind in messages ("experiment")."""

    def __init__(self, what: str, error: type[Exception] = ValueError) -> None:
        super().__init__()
        self.what, self.error = what, error

    def add(self, name: str, spec: T) -> T:
        """Register ``spec`` as ``name`` (once); returns it."""
        if name in self:
            raise ValueError(f"{self.what} {name!r} is registered already")
        self[name] = spec
        return spec

    def spec(self, name: str) -> T:
        """The spec of ``name``, or ``error`` naming the registered ones."""
        if name not in self:
            raise self.error(f"unknown {self.what} {name!r}; choose one of {', '.join(self)}")
        return self[name]
