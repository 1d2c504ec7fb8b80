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

#: The parsed namespace's list of the settings' options the user typed (:func:`typed`), in order.
TYPED = "typed_settings"


def _record(namespace: argparse.Namespace, dest: str) -> None:
    seen = getattr(namespace, TYPED, None)
    if seen is None:
        seen = []
        setattr(namespace, TYPED, seen)
    if dest not in seen:
        seen.append(dest)


class TypedValue(argparse.Action):
    """A setting's option with a value: stored, and recorded as typed (not its default)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None) -> None:
        setattr(namespace, self.dest, values)
        _record(namespace, self.dest)


class TypedSwitch(argparse.Action):
    """A setting's switch that defaults to false (``store_true``), recorded as typed."""

    def __init__(self, option_strings: list[str], dest: str, default: Any = False, help: str | None = None) -> None:
        super().__init__(option_strings, dest, nargs=0, const=True, default=default, help=help)

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None) -> None:
        setattr(namespace, self.dest, True)
        _record(namespace, self.dest)


class TypedToggle(argparse.BooleanOptionalAction):
    """A setting's ``--x/--no-x`` switch (it defaults to true), recorded as typed."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any, option: Any = None) -> None:
        super().__call__(parser, namespace, values, option)
        _record(namespace, self.dest)


def typed(values: dict[str, Any]) -> list[str]:
    """The settings (their ``dest``) whose options were typed on the command line, among the parsed
    ``values`` (``vars(args)``), whatever their value (``--verify-draws 4`` too, the default's):
    what an option given without its parent is found by (:func:`asmgrasp.planner.spec.orphans`)."""
    return list(values.get(TYPED, ()))


def flag_of(name: str) -> str:
    """The option of the setting ``name`` (``verify_draws`` -> ``--verify-draws``)."""
    return "--" + name.replace("_", "-")


#: How a refusal names what an option needs: its parent's option, as it must be given.
NEEDS = {"verify": "--verify K > 0", "oracles": "the oracles (it was given with --no-oracles)"}


def refuse_orphans(values: Any, given: Iterable[str], parents: dict[str, str] | None = None) -> None:
    """An :class:`asmgrasp.errors.InputError` naming the first option typed (``given``: :func:`typed`)
    whose parent is off in ``values`` (:func:`asmgrasp.planner.spec.orphans`: ``--verify-draws``
    without ``--verify``)."""
    from asmgrasp.errors import InputError
    from asmgrasp.planner.spec import orphans

    for child, parent in orphans(values, given, parents):
        raise InputError(f"{flag_of(child)} needs {NEEDS.get(parent, flag_of(parent))}: without it, it does nothing")


def refuse_ignored(given: Iterable[str], ignored: Iterable[str], where: str) -> None:
    """An :class:`asmgrasp.errors.InputError` naming every option typed (``given``: :func:`typed`)
    among ``ignored`` (settings that ``where``, e.g. ``evaluate --task``, does not take): refused
    rather than dropped."""
    from asmgrasp.errors import InputError

    named = [flag_of(n) for n in given if n in set(ignored)]
    if named:
        raise InputError(f"{where} does not take {', '.join(named)}: leave {'it' if len(named) == 1 else 'them'} out")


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
        flag = flag_of(name)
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
            action: Any = TypedToggle if default else TypedSwitch
            parser.add_argument(flag, action=action, default=bool(default), help=text)
            continue
        convert: Any = integer if kind is int else float if kind is float else None
        shown = "" if default is None or name in needed or "default" in text else f" (default {default})"
        default = None if name in needed else default
        parser.add_argument(flag, action=TypedValue, type=convert, default=default, required=name in needed, help=text + shown)


def settings_from(args: argparse.Namespace, config_type: type, names: Iterable[str]) -> dict[str, Any]:
    """The values of the settings ``names`` as parsed, for ``config_type(**...)``."""
    return {n: getattr(args, n) for n in names}


def flag_message(owner: str, setting_name: str, text: str) -> str | None:
    """A setting's error in the command line's words (its flag), if a command made that flag."""
    flag = FLAGS.get((owner, setting_name))
    return None if flag is None else f"{flag} {text}"
