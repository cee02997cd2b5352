"""The rig registry: name -> where the rig class lives.

Rigs are imported when first made, so that commands which only need the names (``log``,
``--help``) do not load numba and compile nothing.
"""

from __future__ import annotations

import functools
import importlib
from typing import TYPE_CHECKING

from twin import commands
from twin.errors import ValidationError
from twin.values import short_repr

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


@functools.cache
def _names(rig: str, group: str) -> frozenset[str]:
    info = make_rig(rig).info
    if group == "mode":
        return frozenset(info.mode_names)
    if group in ("setpoint", "gains"):
        return frozenset(s.name for mode in info.modes for s in (mode.setpoints if group == "setpoint" else mode.gains))
    specs = {"params": info.params, "inject": info.injections, "disturbance": info.disturbances}.get(group, ())
    return frozenset(s.name for s in specs)


def rigs_defining(group: str, name: str) -> list[str]:
    """The rigs whose catalog has setting ``group.name`` (in any of their modes; group ``mode``: a
    mode of that name), for the answer to a name this rig does not know: another rig's is a
    conflict with the twin's state (switch rig), a name no rig has is invalid."""
    return [rig for rig in RIGS if name in _names(rig, group)]


commands.rigs_defining = rigs_defining
