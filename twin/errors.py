"""The twin's error hierarchy: one place where bad input is named and refused.

Every command is validated at the twin's edge (``twin.commands``); a refused command raises one
of these and changes nothing. The HTTP layer maps ``ValidationError`` to 422 and
``ConflictError`` to 409, the CLI prints the message and exits non-zero.
"""

from __future__ import annotations

import math


class TwinError(Exception):
    """Base class of every error the twin raises on purpose.

    Attributes:
        field: dotted name of the offending input (``"gains.k1"``, ``"setpoint.z1"``, ``"mode"``).
        message: what is wrong with it, for a human.
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # Picklable with both arguments: raised in a worker process (an experiment, a sweep),
        # it reaches the service intact instead of breaking the process pool on unpickling.
        return type(self), (self.field, self.message)


class ValidationError(TwinError):
    """The input itself is invalid: wrong type, not finite, out of range, unknown name."""


class ConflictError(TwinError):
    """The input is well formed but does not fit the current rig, mode or state."""


class BusyError(TwinError):
    """The input may be fine, but the service takes no more of its kind now: retry after
    ``retry_after_s`` seconds (HTTP 503 with ``Retry-After``)."""

    def __init__(self, field: str, message: str, retry_after_s: float = 1.0) -> None:
        super().__init__(field, message)
        self.retry_after_s = retry_after_s

    @property
    def retry_after_header(self) -> str:
        """``Retry-After``'s value: whole seconds, at least 1."""
        return str(max(1, math.ceil(self.retry_after_s)))


class RigFailure(TwinError):
    """A rig raised inside ``advance`` (a numba error, a LinAlgError): a bug or a state its
    numerics cannot handle, not bad input. The simulator records it as the fault ``internal``
    and refuses to advance until a reset; the runtime pauses and stays up."""
