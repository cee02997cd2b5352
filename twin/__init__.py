"""maglev-twin's simulation layer: rigs, commands, the simulator and analysis. No I/O."""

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

__all__ = [
    "ChannelSpec", "InjectionSpec", "ModeSpec", "RigInfo", "SettingSpec", "Command", "Disturb", "Reset", "SetGains", "SetInjections",
    "SetMode", "SetParams", "SetSetpoint", "Settings", "command_from_dict", "command_to_dict",
    "commands_from_settings", "ConflictError", "TwinError", "ValidationError", "OperatingPoint",
    "Rig", "DEFAULT_RIG", "RIGS", "make_rig", "Event", "SampleBlock", "Simulator",
]
