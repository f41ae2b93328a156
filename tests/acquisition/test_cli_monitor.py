"""acquisition.cli.monitor: ``gonio monitor DIR``'s arguments, its URL printed once (with the
token it generated for a non-loopback address) and its stop on Ctrl-C."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from ..waiting import HANG_S
from .monitoring import finished_folder, get, state


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return finished_folder(tmp_path_factory)


class _Sub:
    def __init__(self):
        self.parser = argparse.ArgumentParser(prog="gonio")
        self.sub = self.parser.add_subparsers(dest="command")

    def add_parser(self, name, **kwargs):
        return self.sub.add_parser(name, **kwargs)


def test_the_command_line_arguments(capsys):
    from acquisition.cli import main
    from acquisition.cli import monitor as command

    sub = _Sub()
    command.add_parsers(sub)
    args = sub.parser.parse_args(["monitor", "DIR"])
    assert (args.host, args.port, args.token, args.func) == ("127.0.0.1", 8765, None, command.cmd_monitor)
    args = sub.parser.parse_args(["monitor", "DIR", "--host", "0.0.0.0", "--port", "0", "--token", "T" * 8])
    assert (str(args.folder), args.host, args.port, args.token) == ("DIR", "0.0.0.0", 0, "T" * 8)
    assert main(["monitor", "DIR", "--port", "70000"]) == 2  # one line, exit 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--port: expected an integer in [0, 65535], got 70000" in err


def test_gonio_monitor_prints_its_url_once_and_stops_on_ctrl_c(finished):
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "acquisition.cli", "monitor", str(finished), "--host", "0.0.0.0",
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"serving {finished} at http://") and "?token=" in line, line
        token = line.split("?token=")[1].split()[0]
        port = int(line.split("://")[1].split("/")[0].rsplit(":", 1)[1])
        assert get(port, "/api/state")[0] == 401
        assert state(port, token)["campaign"] == "grey-test"
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=HANG_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "Traceback" not in err and token not in err + out
    assert "token was generated" in err
