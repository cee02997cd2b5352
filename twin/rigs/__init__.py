"""The rig registry: name -> where the rig class lives.

Rigs are imported when first made, so that commands which only need the names (``log``,
``--help``) do not load numba and compile nothing.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from twin.commands import short_repr
from twin.errors import ValidationError

if TYPE_CHECKING:
    from twin.rig import Rig

RIGS: dict[str, str] = {"balls": "twin.rigs.balls:BallsRig", "lamstf": "twin.rigs.lamstf:LamstfRig", "angstrom": "twin.rigs.angstrom:AngstromRig"}
DEFAULT_RIG = "balls"


def make_rig(name: str) -> Rig:
    """A new rig by registry name.

    Raises:
        ValidationError: unknown rig (field ``rig``).
    """
    if not isinstance(name, str) or name not in RIGS:
        raise ValidationError("rig", f"unknown rig {short_repr(name)}; known: {', '.join(RIGS)}")
    module, _, cls = RIGS[name].partition(":")
    return getattr(importlib.import_module(module), cls)()
