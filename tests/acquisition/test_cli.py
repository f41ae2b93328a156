import subprocess
import sys

from acquisition.cli import main


def test_usage_errors_exit_2(capsys):
    assert main(["no-such-command"]) == 2
    assert main([]) == 2
    assert main(["demo", "--no-such-flag"]) == 2


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0
    assert "demo" in capsys.readouterr().out


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "acquisition.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "gonio" in out.stdout


def test_every_command_module_registers_the_same_way():
    """Each command group is a module of acquisition.cli with add_parsers(sub); every command
    it adds has a func."""
    import argparse
    import importlib

    from acquisition.cli import COMMANDS, _Registrar

    for module in sorted({m for m, _ in COMMANDS.values()}):
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(f"acquisition.cli.{module}").add_parsers(_Registrar(sub))
        named = {name for name, (m, _) in COMMANDS.items() if m == module}
        assert set(sub.choices) == named, module
        assert all(p.get_default("func") is not None or p._subparsers is not None for p in sub.choices.values())


def _every_parser(parser, prog="gonio"):
    """(prog, parser) for ``gonio`` and every command and subcommand under it."""
    import argparse

    yield prog, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _every_parser(sub, f"{prog} {name}")


def test_every_help_is_plain_text_and_every_command_has_its_own_description():
    """No reST (``literal``, :mod:`x`, `x`) in any --help; report and tradeoff each their own
    text; export, ports, read and park a description with an example."""
    from acquisition.cli import build_parser, plain_text

    helps = {prog: p.format_help() for prog, p in _every_parser(build_parser())}
    assert len(helps) >= 25  # gonio, its 15 commands, calibrate's and radiometric's kinds
    raw = {prog: [m for m in ("``", ":mod:", ":func:", ":class:", ":meth:", ":data:", "`") if m in text]
           for prog, text in helps.items()}
    assert not {prog: marks for prog, marks in raw.items() if marks}
    descriptions = {prog: p.description for prog, p in _every_parser(build_parser())}
    assert descriptions["gonio report"] != descriptions["gonio tradeoff"]
    assert "tradeoff" not in descriptions["gonio report"] and "gonio report" not in descriptions["gonio tradeoff"]
    for command in ("export", "ports", "read", "park"):
        assert f"Example: gonio {command}" in descriptions[f"gonio {command}"], command
    # the one cleaning: roles (with ~ and titles), literals, interpreted text, literal blocks
    assert plain_text("see :mod:`acquisition.scans.fly` and :func:`~drivers.fly.plan`, ``x = 1``, `gonio -h`; keys::") == \
        "see acquisition.scans.fly and plan, x = 1, gonio -h; keys:"
    assert plain_text(":class:`the bench <acquisition.run.bench.Bench>`") == "the bench"


def test_a_usage_error_is_one_line_naming_the_flag(capsys):
    assert main(["process", "DIR", "--resolution", "0"]) == 2
    assert capsys.readouterr().err == ("gonio process: --resolution: expected an integer in [1, 256], got 0 "
                                       "(see gonio process --help)\n")
