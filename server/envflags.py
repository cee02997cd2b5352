"""Environment variables that mirror command-line flags (for containers and supervisors).

Every option of a command registered with ``mirror_flags`` can also be given as
``MAGLEV_TWIN_<FLAG>``: the flag's name without the leading dashes, upper case, ``-`` as ``_``
(``--api-port`` -> ``MAGLEV_TWIN_API_PORT``, ``--token`` -> ``MAGLEV_TWIN_TOKEN``). A flag on the
command line wins over its variable. Values are read as the flag reads them; a repeatable flag
takes a comma-separated list (``MAGLEV_TWIN_ZENOH_CONNECT=tcp/a:7447,tcp/b:7447``) and a switch
takes ``1/true/yes/on`` or ``0/false/no/off``. A bad value is refused like a bad flag, naming
the variable (exit code 2).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import Any

ENV_PREFIX = "MAGLEV_TWIN_"
TRUE = ("1", "true", "yes", "on")
FALSE = ("0", "false", "no", "off", "")


def env_name(option: str) -> str:
    """``--api-port`` -> ``MAGLEV_TWIN_API_PORT``."""
    return ENV_PREFIX + option.lstrip("-").replace("-", "_").upper()


class FlagParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` that keeps the actions it adds (``flags``): argparse lists them only
    privately. Its sub-commands' parsers are ``FlagParser`` too (argparse's default parser class)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.flags: list[argparse.Action] = []
        self.flag_kinds: dict[str, str] = {}  # action dest -> its ``action=`` ("store", "append", "store_true", ...)
        self.commands: dict[str, argparse.ArgumentParser] = {}  # sub-command -> its parser (``add_subparsers``)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args: Any, **kwargs: Any) -> argparse.Action:
        return self._kept(super().add_argument(*args, **kwargs), kwargs)

    def add_argument_group(self, *args: Any, **kwargs: Any) -> Any:
        return self._keeping(super().add_argument_group(*args, **kwargs))

    def add_mutually_exclusive_group(self, **kwargs: Any) -> Any:
        return self._keeping(super().add_mutually_exclusive_group(**kwargs))

    def _kept(self, action: argparse.Action, kwargs: dict[str, Any]) -> argparse.Action:
        kind = str(kwargs.get("action", "store"))
        if kind != "help":
            self.flags.append(action)
            self.flag_kinds[action.dest] = kind
        return action

    def _keeping(self, group: Any) -> Any:
        """``group`` (of this parser's flags), its ``add_argument`` keeping them here too."""
        add = group.add_argument
        group.add_argument = lambda *args, **kwargs: self._kept(add(*args, **kwargs), kwargs)
        return group

    def add_subparsers(self, **kwargs: Any) -> Any:
        commands = super().add_subparsers(**kwargs)
        self.commands = commands.choices
        return commands


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    if not isinstance(parser, FlagParser):
        raise TypeError("mirror_flags needs a FlagParser (server.envflags), which lists its own flags")
    return [a for a in parser.flags if a.option_strings]




def _long_option(action: argparse.Action) -> str:
    return next(o for o in action.option_strings if o.startswith("--"))


def mirror_flags(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Let ``parser``'s options come from the environment too (call after adding them).

    Abbreviated flags are turned off for it: with them, ``--api`` could mean ``--api-port`` or
    ``--api-url`` depending on the version, and whether a flag was given could not be told.
    """
    parser.allow_abbrev = False
    required = []
    for action in _options(parser):
        if action.required:  # checked after the environment is read (apply_environment)
            action.required = False
            required.append(action)
        name = env_name(_long_option(action))
        action.help = f"{action.help or ''} [env {name}]".strip()
    parser.set_defaults(_mirrored=(parser, tuple(required)))
    return parser


def environment_of(parser: argparse.ArgumentParser) -> dict[str, str]:
    """The variables a mirrored parser reads: ``{MAGLEV_TWIN_X: --x}``."""
    return {env_name(_long_option(a)): _long_option(a) for a in _options(parser)}


def _given(action: argparse.Action, argv: Sequence[str]) -> bool:
    return any(token == option or token.startswith(option + "=") for token in argv for option in action.option_strings)


def _convert(action: argparse.Action, text: str) -> Any:
    convert = action.type or str
    try:
        value = convert(text)
    except ValueError:
        if convert in (int, float):  # argparse's own wording
            raise ValueError(f"invalid {convert.__name__} value: {text!r}") from None
        raise
    if action.choices is not None and value not in action.choices:
        raise ValueError(f"must be one of {', '.join(map(str, action.choices))}")
    return value


def apply_environment(args: argparse.Namespace, argv: Sequence[str], environ: Mapping[str, str]) -> None:
    """Fill in ``args`` from the environment for every option not given in ``argv``.

    Does nothing for a command without ``mirror_flags``. Exits with code 2 (``parser.error``)
    on a value the flag would refuse, naming the variable.
    """
    mirrored = getattr(args, "_mirrored", None)
    if mirrored is None:
        return
    del args._mirrored
    parser, required = mirrored
    for action in _options(parser):
        name = env_name(_long_option(action))
        if name not in environ or _given(action, argv):
            continue
        text = environ[name].strip()
        try:
            kind = parser.flag_kinds[action.dest]
            if kind in ("store_true", "store_false"):
                if text.lower() not in TRUE + FALSE:
                    raise ValueError(f"expected one of {', '.join(TRUE + FALSE[:-1])}")
                value = (text.lower() in TRUE) == (kind == "store_true")
            elif kind == "append":
                value = [_convert(action, item.strip()) for item in text.split(",") if item.strip()] or None
            else:
                value = _convert(action, text)
        except (ValueError, TypeError, argparse.ArgumentTypeError) as error:
            parser.error(f"{name}={environ[name]!r}: {error}")
        setattr(args, action.dest, value)
    missing = [_long_option(a) for a in required if getattr(args, a.dest) is None]
    if missing:
        parser.error(f"the following arguments are required: {', '.join(missing)} (or {', '.join(map(env_name, missing))})")
