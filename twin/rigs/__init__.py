"""The rig registry: name -> rig factory."""

from __future__ import annotations

from collections.abc import Callable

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
    if name not in RIGS:
        raise ValidationError("rig", f"unknown rig {name!r}; known: {', '.join(RIGS)}")
    return RIGS[name]()
