"""Errors raised by the driver-model numerics (all ``ValueError`` subclasses: bad input, not bugs)."""

from __future__ import annotations


class DriverModelError(ValueError):
    """Base class: an input to the driver model is invalid. The message names field, value and expectation."""


class SessionFormatError(DriverModelError):
    """A simulator-session file is malformed (missing column, non-monotonic time, wrong units, too short)."""


class CycleError(DriverModelError):
    """A drive cycle is unknown or malformed."""


class SimulationSpecError(DriverModelError):
    """A what-if simulation spec is invalid; ``field`` names the offending key."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
