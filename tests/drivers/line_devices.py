"""Helpers for the tests of the line instruments and their emulators (one copy for all)."""

from __future__ import annotations

import contextlib
import threading
from typing import Iterator, TypeVar

from drivers.errors import DeviceError
from simulator.emulators.line import LineEmulator
from simulator.emulators.pty import PtyEmulator

from ..waiting import HANG_S

E = TypeVar("E", bound=LineEmulator)
D = TypeVar("D")


@contextlib.contextmanager
def serving(emu: E) -> Iterator[E]:
    """The emulator, closed afterwards; then it must have had no internal error (an emulator bug)."""
    with emu:
        yield emu
    assert not emu.internal_errors


@contextlib.contextmanager
def closing_quietly(device: D) -> Iterator[D]:
    """The device, closed afterwards even if a test left it faulted on purpose (close() may raise)."""
    try:
        yield device
    finally:
        with contextlib.suppress(DeviceError):  # the port is closed even when close() raises
            device.close()  # type: ignore[attr-defined]


def pairs(emu: LineEmulator) -> list[tuple[str, str | None]]:
    """The emulator's log as (command, reply) pairs."""
    return [(x.command, x.reply) for x in emu.exchanges]


class FarEnd(PtyEmulator):
    """The other end of the pty: records what arrives, answers ``ASK`` with ``ANSWER``, and
    sends whatever a test gives it."""

    name = "far-end"

    def __init__(self) -> None:
        self.received = bytearray()
        self._arrived = threading.Condition()
        super().__init__()

    def on_bytes(self, data: bytes) -> None:
        with self._arrived:
            self.received += data
            self._arrived.notify_all()
        if data.rstrip(b"\r\n").endswith(b"ASK"):
            self.send(b"ANSWER\r\n")

    def wait_for(self, data: bytes) -> bytes:
        with self._arrived:
            assert self._arrived.wait_for(lambda: self.received.endswith(data), HANG_S), bytes(self.received)
            return bytes(self.received)
