"""A line emulator driven by raw pyserial over its pty (no driver): what the line emulators' tests share."""

from __future__ import annotations

import contextlib

import serial

from ..waiting import NO_REPLY_S, REPLY_S


@contextlib.contextmanager
def emulator(cls, *args, **kwargs):
    e = cls(*args, **kwargs)
    try:
        yield e
    finally:
        e.close()
    assert not e.internal_errors


@contextlib.contextmanager
def wire(port: str):
    s = serial.Serial(port, 9600, timeout=REPLY_S)  # readline returns as soon as the line is in
    try:
        yield s
    finally:
        s.close()


def ask(s: serial.Serial, line: str, timeout: float | None = None) -> str:
    """Send ``line``, return the reply line ("" if none came within ``timeout``, default REPLY_S)."""
    previous = s.timeout
    if timeout is not None:
        s.timeout = timeout
    try:
        s.write(line.encode("ascii") + b"\n")
        return s.readline().decode("ascii").rstrip("\n")
    finally:
        s.timeout = previous


def no_reply(s: serial.Serial, line: str) -> bool:
    """Whether ``line`` gets no reply (listening NO_REPLY_S: a slow machine cannot make one come)."""
    return ask(s, line, timeout=NO_REPLY_S) == ""
