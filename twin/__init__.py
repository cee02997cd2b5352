"""maglev-twin's simulation layer: rigs, commands, the simulator and analysis. No I/O.

The names below are imported on first use (PEP 562), so that a command that needs only the
errors or the rig names (``maglev-twin log``, ``--help``) starts in a tenth of a second instead
of loading scipy and numba (1.5 s, and far more on a loaded machine).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_WHERE = {
    "twin.catalog": ("ChannelSpec", "InjectionSpec", "ModeSpec", "RigInfo", "SettingSpec"),
    "twin.commands": ("Command", "Disturb", "Reset", "SetGains", "SetInjections", "SetMode", "SetParams", "SetSetpoint", "Settings",
                      "command_from_dict", "command_to_dict", "commands_from_settings"),
    "twin.errors": ("ConflictError", "TwinError", "ValidationError"),
    "twin.rig": ("OperatingPoint", "Rig"),
    "twin.rigs": ("DEFAULT_RIG", "RIGS", "make_rig"),
    "twin.simulator": ("Event", "SampleBlock", "Simulator"),
}
_MODULE_OF = {name: module for module, names in _WHERE.items() for name in names}
__all__ = [
    "ChannelSpec", "InjectionSpec", "ModeSpec", "RigInfo", "SettingSpec", "Command", "Disturb", "Reset", "SetGains", "SetInjections",
    "SetMode", "SetParams", "SetSetpoint", "Settings", "command_from_dict", "command_to_dict",
    "commands_from_settings", "ConflictError", "TwinError", "ValidationError", "OperatingPoint",
    "Rig", "DEFAULT_RIG", "RIGS", "make_rig", "Event", "SampleBlock", "Simulator",
]
assert sorted(__all__) == sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'twin' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once
    return value


if TYPE_CHECKING:
    from twin.catalog import ChannelSpec, InjectionSpec, ModeSpec, RigInfo, SettingSpec
    from twin.commands import (
        Command,
        Disturb,
        Reset,
        SetGains,
        SetInjections,
        SetMode,
        SetParams,
        SetSetpoint,
        Settings,
        command_from_dict,
        command_to_dict,
        commands_from_settings,
    )
    from twin.errors import ConflictError, TwinError, ValidationError
    from twin.rig import OperatingPoint, Rig
    from twin.rigs import DEFAULT_RIG, RIGS, make_rig
    from twin.simulator import Event, SampleBlock, Simulator
