"""Light sources: AlwaysOnLight, and SerialShutter against its emulator over a pty."""

from __future__ import annotations

import time

import pytest

from drivers.errors import DeviceError, DeviceTimeoutError, HardwareFault, NotConnectedError, ProtocolError
from drivers.light import AlwaysOnLight, SerialShutter
from simulator.clock import VirtualClock
from simulator.emulators.shutter import ShutterEmulator

from ..waiting import HANG_S, REPLY_S
from .line_devices import closing_quietly, pairs, serving


@pytest.fixture
def clock() -> VirtualClock:
    return VirtualClock()


@pytest.fixture
def emu(clock):
    with serving(ShutterEmulator(clock=clock, move_s=0.3)) as e:
        yield e


@pytest.fixture
def shutter(emu, clock):
    with closing_quietly(SerialShutter(emu.port, timeout_s=REPLY_S, clock=clock, name="lamp shutter")) as s:
        yield s


# -- AlwaysOnLight ------------------------------------------------------------------------------
def test_always_on_light_cannot_be_switched_off():
    with AlwaysOnLight("halogen") as light:
        light.on()
        assert light.is_on()
        with pytest.raises(DeviceError, match=r"light halogen: this light cannot be switched off .*dark measurements are impossible"):
            light.off()
        assert light.is_on()
    light.close()  # idempotent, never raises


def test_always_on_light_checks_timeouts():
    with pytest.raises(ValueError, match="timeout_s"):
        AlwaysOnLight().is_on(timeout_s=-1)


# -- SerialShutter: exchanges ---------------------------------------------------------------------
def test_on_off_exchanges_and_verification(shutter, emu, clock):
    assert not shutter.is_on()
    shutter.on()
    assert emu.is_open and shutter.is_on()
    shutter.off()
    assert not emu.is_open
    assert pairs(emu) == [
        ("STATE?", "CLOSED"),
        ("OPEN", "OK"), ("STATE?", "OPEN"),
        ("STATE?", "OPEN"),
        ("CLOSE", "OK"), ("STATE?", "CLOSED"),
    ]
    assert clock.now() == pytest.approx(0.6)  # two moves of 0.3 s, in virtual time


def test_stuck_shutter_is_detected(shutter, emu):
    shutter.on()
    emu.stuck = True
    with pytest.raises(HardwareFault, match=r"shutter lamp shutter .*reports OPEN after CLOSE \(expected CLOSED\)"):
        shutter.off()
    assert emu.is_open


def test_err_reply_is_a_hardware_fault_with_the_text(shutter, emu):
    emu.error_next("jammed")
    with pytest.raises(HardwareFault, match=r"'OPEN' failed: jammed"):
        shutter.on()
    assert not emu.is_open


@pytest.mark.parametrize("reply, match", [(b"MAYBE", "expected 'OPEN' or 'CLOSED'"), (b"", "expected 'OPEN' or 'CLOSED'")])
def test_unexpected_state_reply(shutter, emu, reply, match):
    emu.garble_next_reply(reply)
    with pytest.raises(ProtocolError, match=match):
        shutter.is_on()


def test_unexpected_ack(shutter, emu):
    emu.garble_next_reply(b"DONE")
    with pytest.raises(ProtocolError, match=r"reply to 'OPEN' is 'DONE', expected 'OK'"):
        shutter.on()


def test_dropped_reply_times_out(shutter, emu):
    emu.drop_next_reply()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError, match="OPEN"):
        shutter.on(timeout_s=0.2)
    # its own timeout (not the shutter's default, REPLY_S), and one attempt
    assert 0.19 <= time.monotonic() - t0 < REPLY_S / 2
    assert emu.wait_for_commands(1, timeout_s=HANG_S) and emu.commands == ["OPEN"]  # logged, however late


# -- life cycle -----------------------------------------------------------------------------------
def test_close_closes_the_shutter_before_the_port(shutter, emu):
    shutter.on()
    shutter.close()
    assert not emu.is_open
    assert pairs(emu)[-2:] == [("CLOSE", "OK"), ("STATE?", "CLOSED")]
    n = len(emu.commands)
    shutter.close()
    assert len(emu.commands) == n
    with pytest.raises(NotConnectedError, match="closed"):
        shutter.is_on()


def test_close_with_a_stuck_shutter_raises_and_still_closes_the_port(shutter, emu):
    shutter.on()
    emu.stuck = True
    with pytest.raises(HardwareFault, match="stuck"):
        shutter.close()
    with pytest.raises(NotConnectedError):
        shutter.on()


def test_context_manager_closes_the_shutter_and_keeps_the_original_error(emu, clock):
    with pytest.raises(KeyError):
        with SerialShutter(emu.port, timeout_s=REPLY_S, clock=clock) as s:
            s.on()
            emu.stuck = True  # close() will fail as well; the KeyError must win
            raise KeyError("original")
    emu.stuck = False
    with SerialShutter(emu.port, timeout_s=REPLY_S, clock=clock) as s:
        s.on()
    assert not emu.is_open


def test_settle_time_waits_on_the_clock(emu, clock):
    t0 = time.monotonic()
    with SerialShutter(emu.port, clock=clock, settle_s=2.0):
        assert clock.now() == pytest.approx(2.0)
    assert time.monotonic() - t0 < 2.0  # really settling would take 2 s by itself


def test_missing_port_names_the_path():
    with pytest.raises(NotConnectedError, match="/dev/gonio-no-such-shutter"):
        SerialShutter("/dev/gonio-no-such-shutter")
