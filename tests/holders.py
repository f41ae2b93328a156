"""Other processes, for the ownership tests: a real process that holds a port, a bench or a
folder until the test lets it go, and a ``gonio`` command run as a process of its own."""

from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Iterator

from .waiting import HANG_S

REPO = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def holding(code: str) -> Iterator[subprocess.Popen]:
    """A Python process that runs ``code`` (which opens and holds something), says so, and
    holds it until the test leaves the block (its stdin closed) — or kills it meanwhile."""
    script = textwrap.dedent(code) + '\nimport sys\nprint("held", flush=True)\nsys.stdin.read()\n'
    proc = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], HANG_S)  # a safety net, never a measurement
        line = proc.stdout.readline() if ready else ""
        if line.strip() != "held":
            proc.kill()
            raise AssertionError(f"the holder process did not hold: {proc.communicate(timeout=HANG_S)[1]}")
        yield proc
    finally:
        if proc.poll() is None:
            proc.stdin.close()
        proc.wait(HANG_S)
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            if not pipe.closed:
                pipe.close()


def gonio(*args: str) -> subprocess.Popen:
    """``gonio ARGS`` started as a process of its own (output to pipes)."""
    return subprocess.Popen([sys.executable, "-m", "acquisition.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO, env={**os.environ, "PYTHONUNBUFFERED": "1"})


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    """Wait for ``proc`` to end: (exit code, stdout, stderr)."""
    out, err = proc.communicate(timeout=HANG_S)
    return proc.returncode, out, err
