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
    if not isinstance(name, str) or name not in RIGS:
        shown = repr(name) if len(repr(name)) <= 60 else repr(name)[:60] + "..."
        raise ValidationError("rig", f"unknown rig {shown}; known: {', '.join(RIGS)}")
    return RIGS[name]()
