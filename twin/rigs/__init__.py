"""The rig registry: name -> rig factory."""

from __future__ import annotations

from collections.abc import Callable

from twin.commands import short_repr
from twin.errors import ValidationError
from twin.rig import Rig
from twin.rigs.balls import BallsRig

RIGS: dict[str, Callable[[], Rig]] = {"balls": BallsRig}
DEFAULT_RIG = "balls"


def make_rig(name: str) -> Rig:
    """A new rig by registry name.

    Raises:
        ValidationError: unknown rig (field ``rig``).
    """
    if not isinstance(name, str) or name not in RIGS:
        raise ValidationError("rig", f"unknown rig {short_repr(name)}; known: {', '.join(RIGS)}")
    return RIGS[name]()
