"""Helpers for the tests of the line instruments and their emulators (one copy for all)."""

from __future__ import annotations

import contextlib
from typing import Iterator, TypeVar

from drivers.errors import DeviceError
from simulator.emulators.line import LineEmulator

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
