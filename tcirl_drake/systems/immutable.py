"""A base for the frozen dataclasses that systems keep in abstract state or send on ports.

Drake copies a Python abstract value with ``copy.deepcopy`` whenever it copies a context
or prepares an unrestricted update, which happens at every periodic event: a controller
plan of many steps, each with 18 joint positions, was copied thousands of times a second
(13 % of a run's wall time). These values are never changed in place (systems build new
ones with ``dataclasses.replace``, and copy arrays before writing to them), so a copy can
be the value itself.
"""

from __future__ import annotations


class Immutable:
    __slots__ = ()

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self
