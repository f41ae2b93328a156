"""The serial shutter's emulator (simulator/emulators/shutter.py), driven by raw pyserial over its pty."""

from __future__ import annotations

import pytest

from simulator.clock import VirtualClock
from simulator.emulators.shutter import ShutterEmulator

from .line_wire import ask, emulator, wire


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


def test_shutter_protocol_and_stuck_fault(clock):
    with emulator(ShutterEmulator, clock=clock, move_s=0.25) as e, wire(e.port) as s:
        assert ask(s, "STATE?") == "CLOSED"
        assert ask(s, "OPEN") == "OK" and ask(s, "STATE?") == "OPEN"
        assert clock.now() == pytest.approx(0.25)
        assert ask(s, "open") == "ERR unknown command"
        e.stuck = True
        assert ask(s, "CLOSE") == "OK" and ask(s, "STATE?") == "OPEN"
        e.error_next("jammed")
        assert ask(s, "CLOSE") == "ERR jammed"
        assert e.moves == 1


def test_every_move_takes_its_time_on_the_clock_and_a_query_none(clock):
    with emulator(ShutterEmulator, clock=clock, move_s=0.5) as e, wire(e.port) as s:
        assert not e.is_open
        for command, state, t in (("OPEN", "OPEN", 0.5), ("OPEN", "OPEN", 1.0), ("CLOSE", "CLOSED", 1.5)):
            assert ask(s, command) == "OK"
            assert ask(s, "STATE?") == state and clock.now() == pytest.approx(t)
        assert e.moves == 3 and not e.is_open


def test_queued_errors_answer_in_order_and_move_nothing(clock):
    with emulator(ShutterEmulator, clock=clock, move_s=0.25) as e, wire(e.port) as s:
        e.error_next("blade jammed")
        e.error_next()  # the default text
        assert ask(s, "OPEN") == "ERR blade jammed"
        assert ask(s, "STATE?") == "ERR jammed"  # any command takes the next error
        assert (e.state, e.moves, clock.now()) == ("CLOSED", 0, 0.0)
        assert ask(s, "OPEN") == "OK" and e.is_open


def test_a_shutter_stuck_from_power_on_acknowledges_and_stays_closed(clock):
    with emulator(ShutterEmulator, clock=clock, stuck=True) as e, wire(e.port) as s:
        assert ask(s, "OPEN") == "OK"
        assert ask(s, "STATE?") == "CLOSED" and e.moves == 0
        assert ask(s, "HALT") == "ERR unknown command"
        assert [x.command for x in e.exchanges] == ["OPEN", "STATE?", "HALT"]
