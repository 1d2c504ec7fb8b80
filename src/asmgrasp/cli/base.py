"""The command line's plumbing: the registry of commands, the parser, and options made from the
settings of a config dataclass.

A command is registered by the module that implements it (``@command(stage, name, help,
arguments)``); ``asmgrasp --help`` lists the registry. An option that sets a field of a config
dataclass is made from the field (:func:`setting_arguments`): its type and default are the
field's, its help text the field's ``metadata["help"]`` (:func:`asmgrasp.config.setting`), so the default and the
help are written once, beside the setting. A library error about a setting names the setting
(:class:`asmgrasp.errors.SettingError`); the command line maps it to the flag (:data:`FLAGS`).
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, NoReturn

Run = Callable[[argparse.Namespace], None]


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


class Parser(argparse.ArgumentParser):
    """argparse that reports a usage error as one line (``--help`` still shows the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"asmgrasp: error: {message} (see {self.prog} --help)\n")


@dataclass(frozen=True)
class Command:
    """One command: ``asmgrasp STAGE [NAME] ...``."""

    stage: str
    name: str | None  # the subcommand (None: the stage is the command)
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Run


#: Stages that group subcommands, with their help, in the order of ``asmgrasp --help``.
STAGES: dict[str, str] = {}
#: Every command, in registration order.
COMMANDS: dict[tuple[str, str | None], Command] = {}
#: (config class, setting) -> the flag that sets it, for the commands built from settings.
FLAGS: dict[tuple[str, str], str] = {}
#: Stages in the order they were first registered (that of ``asmgrasp --help``).
ORDER: list[str] = []


def stage(name: str, help: str) -> None:
    """Register a stage that groups subcommands (``asmgrasp parts generate``)."""
    STAGES.setdefault(name, help)
    if name not in ORDER:
        ORDER.append(name)


def command(
    stage_name: str, name: str | None, help: str, arguments: Callable[[argparse.ArgumentParser], None]
) -> Callable[[Run], Run]:
    """Register the decorated function as ``asmgrasp STAGE [NAME]`` with the options ``arguments`` adds."""

    def register(run: Run) -> Run:
        if (stage_name, name) in COMMANDS:
            raise ValueError(f"asmgrasp {stage_name} {name or ''} is registered twice")
        COMMANDS[(stage_name, name)] = Command(stage_name, name, help, arguments, run)
        if stage_name not in ORDER:
            ORDER.append(stage_name)
        return run

    return register


def build(parser: argparse.ArgumentParser) -> None:
    """Add every registered stage and command to ``parser``."""
    stages = parser.add_subparsers(dest="stage", required=True, metavar="{" + ",".join(ORDER) + "}")
    for s in ORDER:
        subs = [c for c in COMMANDS.values() if c.stage == s and c.name is not None]
        if subs:
            group = stages.add_parser(s, help=STAGES[s]).add_subparsers(dest="cmd", required=True)
            for c in subs:
                c.arguments(group.add_parser(c.name or "", help=c.help))
        else:
            c = COMMANDS[(s, None)]
            c.arguments(stages.add_parser(s, help=c.help))


# --- options from settings -----------------------------------------------------------------------


def setting_arguments(
    parser: argparse.ArgumentParser, config_type: type, names: Iterable[str], required: Iterable[str] = ()
) -> None:
    """An option ``--name`` per setting ``name`` of ``config_type``: the field's type, default and
    help (``metadata["help"]``); a bool is a switch (``--x/--no-x`` where it defaults to true)."""
    hints = typing.get_type_hints(config_type)
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    needed = set(required)
    for name in names:
        f = fields[name]
        flag = "--" + name.replace("_", "-")
        FLAGS[(config_type.__name__, name)] = flag
        text = f.metadata.get("help")
        if not text:
            raise TypeError(f"{config_type.__name__}.{name} has no help text (metadata['help'])")
        if f.metadata.get("choices") is not None:
            text = f"{text}: {f.metadata['choices']()}"
        default = None if f.default is dataclasses.MISSING else f.default
        kind = hints[name]
        if typing.get_origin(kind) in (typing.Union, types.UnionType):  # X | None: an X, None when not given
            kind = next(a for a in typing.get_args(kind) if a is not type(None))
        if kind is bool:
            action: Any = argparse.BooleanOptionalAction if default else "store_true"
            parser.add_argument(flag, action=action, default=bool(default), help=text)
            continue
        convert: Any = integer if kind is int else float if kind is float else None
        shown = "" if default is None or name in needed or "default" in text else f" (default {default})"
        parser.add_argument(
            flag, type=convert, default=None if name in needed else default, required=name in needed, help=text + shown
        )


def settings_from(args: argparse.Namespace, config_type: type, names: Iterable[str]) -> dict[str, Any]:
    """The values of the settings ``names`` as parsed, for ``config_type(**...)``."""
    return {n: getattr(args, n) for n in names}


def flag_message(owner: str, setting_name: str, text: str) -> str | None:
    """A setting's error in the command line's words (its flag), if a command made that flag."""
    flag = FLAGS.get((owner, setting_name))
    return None if flag is None else f"{flag} {text}"
