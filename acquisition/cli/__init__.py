"""The ``gonio`` command line: subcommands on top of every package.

``main(argv) -> int`` is what the console script and the tests call. Each command group is
a module of this package (:data:`COMMANDS` names it) with ``add_parsers(sub)``, which adds
its commands to the ``gonio`` subparsers and sets each one's ``func(args) -> int``; the
commands print their results, the library modules they call only log. An error the library
raises becomes one line on stderr here: exit code 2 for bad input (``ValueError``,
``OSError``, ``LookupError``, a move outside the limits), 1 for a device fault.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
from typing import Iterable, Sequence

from drivers.errors import DeviceError, LimitError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


#: Every command: the module of this package that defines its arguments and runs it, and its
#: line in ``gonio --help``. A module loads only when one of its commands is asked for, so
#: ``gonio --help`` and ``gonio status`` import nothing of processing, SciPy or the camera stack.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "a complete simulated campaign: plan, run, process, report"),
    "plan": ("campaign", "plan a campaign on a rig: counts, order, estimated duration"),
    "run": ("campaign", "run (or resume) a campaign into a folder"),
    "export": ("campaign", "export a campaign folder's samples"),
    "process": ("process", "turn a campaign folder into products/ (matrix, textures, fits, report)"),
    "report": ("report", "write DIR/products/report.md with figures (spectrum, errors, slices, textures)"),
    "tradeoff": ("report", "simulate a campaign at several resolutions: planned hours against error"),
    "ports": ("manual", "list serial ports and their USB latency timers"),
    "status": ("manual", "a rig's servos, meter and light (--rig), or a campaign folder's progress (DIR)"),
    "move": ("manual", "move axes together to joint angles, verify, print the positions"),
    "read": ("manual", "take N detector readings: mean and standard deviation"),
    "park": ("manual", "move every axis to its park position"),
    "emulate": ("emulate", "emulate the rig's serial devices on ptys, until interrupted"),
    "monitor": ("monitor", "serve a live page of a campaign folder (running or finished) in a browser"),
    "calibrate": ("calibrate", "geometric and radiometric calibrations: camera, pose, arm zeros, radiometry"),
}


#: reST markup in the docstrings the descriptions are built from: ``literal``, :role:`target`
#: (``~a.b.c`` shows ``c``; ``Title <target>`` shows the title), `interpreted`, and a literal
#: block's ``::``.
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`<]*?)\s*(?:<[^`>]*>)?`")
_LITERAL = re.compile(r"``(.+?)``", re.S)
_INTERPRETED = re.compile(r"`([^`\n]+)`")


def plain_text(text: str) -> str:
    """``text`` without reST markup, as a terminal should show it: the one cleaning of every
    ``--help`` (:class:`GonioParser`)."""
    def role(m: re.Match) -> str:
        target = m.group(1)
        return target.rsplit(".", 1)[-1] if m.group(0).split("`", 1)[1].startswith("~") else target

    text = _ROLE.sub(role, text)
    text = _LITERAL.sub(r"\1", text)
    text = _INTERPRETED.sub(r"\1", text)
    return re.sub(r"(\S)::$", r"\1:", text, flags=re.M)


class GonioParser(argparse.ArgumentParser):
    """The parser of ``gonio`` and of each of its commands (subparsers are made of the same
    class): help without reST markup, and a usage error in one line naming the flag —
    ``gonio process: --resolution: expected an integer >= 1, got 0`` — exit code 2."""

    def format_help(self) -> str:
        return plain_text(super().format_help())

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: {message.removeprefix('argument ')} (see {self.prog} --help)\n")


class _Registrar:
    """What a command module's ``add_parsers(sub)`` is given: the subparsers action, with
    each command's help line taken from :data:`COMMANDS`."""

    def __init__(self, sub: argparse._SubParsersAction):
        self.sub = sub

    def add_parser(self, name: str, **kwargs) -> argparse.ArgumentParser:
        return self.sub.add_parser(name, help=COMMANDS[name][1], **kwargs)


def build_parser(commands: Iterable[str] | None = None) -> argparse.ArgumentParser:
    """The ``gonio`` parser, with the full arguments of ``commands`` (None: of every command).

    The other commands are listed by name and help line only, without importing their module.
    """
    parser = GonioParser(
        prog="gonio",
        description="Acquisition and control for gonio-reflectometers. "
                    "`gonio COMMAND --help` explains each command.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    full = ({COMMANDS[c][0] for c in COMMANDS} if commands is None
            else {COMMANDS[c][0] for c in commands if c in COMMANDS})
    registered: set[str] = set()
    for name, (module, text) in COMMANDS.items():
        if module not in full:
            sub.add_parser(name, help=text, add_help=False)
        elif module not in registered:
            registered.add(module)
            importlib.import_module(f".{module}", __package__).add_parsers(_Registrar(sub))
    return parser


def _command_in(argv: Sequence[str]) -> str | None:
    """The command named in ``argv``: its first word that is not an option (``-v`` takes no value)."""
    return next((a for a in argv if not a.startswith("-")), None)


def read_back(exc: BaseException) -> str:
    """``"; read back: ..."``: what the bench read back once it had made itself safe, when the
    error came through an open bench (acquisition.run.safe_state); else nothing."""
    state = getattr(exc, "safe_state", None)
    return f"; read back: {state.describe()}" if state is not None else ""


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser([_command_in(argv) or ""])
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        return int(exc.code or 0)
    logging.basicConfig(
        level=[logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)],
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except KeyboardInterrupt as exc:
        print(f"gonio: interrupted{read_back(exc)}", file=sys.stderr)
        return 130
    except LimitError as exc:  # bad input: a move outside the soft limits
        print(f"gonio {args.command}: {exc}{read_back(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except DeviceError as exc:  # the hardware failed: not there, timeouts, faults, protocol errors
        print(f"gonio {args.command}: {exc}{read_back(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except (ValueError, OSError, LookupError) as exc:
        print(f"gonio {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE
