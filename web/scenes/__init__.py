"""Rig scenes for the dashboard's 3D view: one module per rig, a shared base, a registry.

A rig brings its scene here (``SCENES``); the dashboard asks ``scene_for(rig)`` and uses only
the ``RigScene`` contract (``web.scenes.base``). A rig without a scene gets plots and controls
only. Scene modules are imported when first asked for, as the rig registry does.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from web.scenes.base import (
    NodeState,
    RigScene,
    apply_nodes,
    current_color,
    magnify_offset,
    magnify_pose,
    magnify_position,
    magnify_rotation,
    magnify_value,
    signed_current_color,
)


def _lazy(target: str) -> Callable[[], RigScene]:
    module, _, name = target.partition(":")

    def make() -> RigScene:
        return getattr(importlib.import_module(module), name)()

    make.__qualname__ = make.__name__ = f"make_{name}"
    return make


SCENES: dict[str, Callable[[], RigScene]] = {
    "angstrom": _lazy("web.scenes.angstrom:AngstromScene"),
    "balls": _lazy("web.scenes.balls:BallsScene"),
    "lamstf": _lazy("web.scenes.lamstf:LamstfScene"),
}
"""Rig name -> a factory of its scene."""


def scene_for(rig: str) -> RigScene | None:
    """A new scene for ``rig``, or None when the rig has no scene (show plots and controls
    only)."""
    factory = SCENES.get(rig)
    return factory() if factory is not None else None


def __getattr__(name: str) -> Any:  # ``from web.scenes import BallsScene`` without importing it eagerly
    if name == "AngstromScene":
        from web.scenes.angstrom import AngstromScene

        return AngstromScene
    if name == "BallsScene":
        from web.scenes.balls import BallsScene

        return BallsScene
    if name == "LamstfScene":
        from web.scenes.lamstf import LamstfScene

        return LamstfScene
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "SCENES", "AngstromScene", "BallsScene", "LamstfScene", "NodeState", "RigScene", "apply_nodes", "current_color", "magnify_offset", "magnify_pose",
    "magnify_position", "magnify_rotation", "magnify_value", "scene_for", "signed_current_color",
]
