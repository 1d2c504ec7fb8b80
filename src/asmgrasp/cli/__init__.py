"""The ``asmgrasp`` command: parse, call the library, print. Errors become one line and exit 2.

Each command lives in the module of its stage (``asmgrasp.cli.parts``, ``.sim``, ``.data``,
``.train``, ``.plan``, ``.evaluate``, ``.serve``, ``.demo``) and registers itself
(:func:`asmgrasp.cli.base.command`); the parser and ``asmgrasp --help`` are built from that registry.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence

from asmgrasp import __version__
from asmgrasp.cli.base import COMMANDS, Parser, Run, build, flag_message
from asmgrasp.errors import AsmgraspError, SettingError


class _Terminated(BaseException):
    """SIGTERM, raised so that cleanup handlers run like on Ctrl-C."""


#: Whether this run got SIGTERM: the exception raised in the handler can reach ``main`` as another
#: one (NumPy turns an exception raised inside its structured-array comparison into a TypeError).
_SIGTERM_SEEN: list[bool] = [False]


def on_sigterm(signum: int, frame: object) -> None:
    _SIGTERM_SEEN[0] = True
    raise _Terminated


#: The command modules in the order of the pipeline (that of ``asmgrasp --help``); each registers its commands.
MODULES = ("cell", "parts", "tasks", "sim", "locate", "data", "train", "plan", "observe", "evaluate", "serve", "demo")
for _module in MODULES:
    importlib.import_module(f"asmgrasp.cli.{_module}")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="asmgrasp", description="Robust, precise, task-oriented grasps for assembly.")
    parser.add_argument("--version", action="version", version=f"asmgrasp {__version__}")
    build(parser)
    return parser


#: What runs each command (a test may stand in for one).
RUNS: dict[tuple[str, str | None], Run] = {key: c.run for key, c in COMMANDS.items()}


_KEPT = {
    None: "nothing of the unfinished batch was kept",
    "collect": "the dataset keeps every part finished: run the same command to resume",
}


def _value_options(parser: argparse.ArgumentParser) -> set[str]:
    """Every option string, in every subcommand, that takes a value."""
    out: set[str] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= _value_options(sub)
        elif action.option_strings and action.nargs != 0:
            out |= set(action.option_strings)
    return out


def _negative_values(argv: list[str], parser: argparse.ArgumentParser) -> list[str]:
    """``--flag -0.03,0,0.005`` as ``--flag=-0.03,0,0.005``: argparse takes a value that starts with
    a minus sign for an option unless it is one plain number."""
    import re

    options = _value_options(parser)
    out: list[str] = []
    skip = False
    for k, token in enumerate(argv):
        if skip:
            skip = False
            continue
        if token in options and k + 1 < len(argv) and re.match(r"^-\.?\d", argv[k + 1]):
            out.append(f"{token}={argv[k + 1]}")
            skip = True
        else:
            out.append(token)
    return out


def _check_numbers(args: argparse.Namespace) -> None:
    """Every numeric option against its range (:data:`asmgrasp.bounds.CLI`), before any work."""
    from asmgrasp.bounds import CLI, VERB_CLI

    ranges = {**CLI, **VERB_CLI.get((getattr(args, "stage", None), getattr(args, "cmd", None)), {})}
    for dest, bound in ranges.items():
        value = getattr(args, dest, None)
        if isinstance(value, int | float) and not isinstance(value, bool):  # collect --parts is a directory
            bound.check(value, "--" + dest.replace("_", "-"))


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_negative_values(list(sys.argv[1:] if argv is None else argv), parser))
    _SIGTERM_SEEN[0] = False
    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        try:
            _check_numbers(args)
            RUNS[(args.stage, getattr(args, "cmd", None))](args)
        except Exception:
            if _SIGTERM_SEEN[0]:  # the termination, transformed on its way up
                raise _Terminated from None
            raise
    except AsmgraspError as exc:
        mapped = flag_message(exc.owner, exc.setting, exc.text) if isinstance(exc, SettingError) else None
        print(f"asmgrasp: error: {mapped or exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (| head): stop quietly
        sys.stderr.close()
        return 0
    except OSError as exc:  # a write that failed mid-run (the disk filled, a directory vanished): one line, not a traceback
        where = f" {exc.filename!r}" if exc.filename else ""
        print(f"asmgrasp: error: cannot read or write{where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"asmgrasp: interrupted; {_KEPT.get(args.stage, _KEPT[None])}", file=sys.stderr)
        return 130
    except _Terminated:
        print(f"asmgrasp: terminated; {_KEPT.get(args.stage, _KEPT[None])}", file=sys.stderr)
        return 143
    except Exception as exc:  # a bug, not the input's fault: one line that says so (the traceback on request)
        if os.environ.get("ASMGRASP_TRACEBACK"):
            raise
        text = " ".join(str(exc).split())[:300]
        print(
            f"asmgrasp: internal error: {type(exc).__name__}: {text} (a bug in asmgrasp: please report it with the "
            "command; ASMGRASP_TRACEBACK=1 shows where)",
            file=sys.stderr,
        )
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
