"""One owner per port (drivers.ownership): real processes, real ptys, the real drivers."""

import os
import signal

import pytest

from drivers.dynamixel import DynamixelBus
from drivers.keithley6485 import Keithley6485
from drivers.ownership import Busy, hold, hold_port, holder, left_behind, port_lock_path
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator

from ..holders import holding
from ..waiting import HANG_S
from .dynamixel_bench import BAUD, SERVOS, axis_config, two_servos
from .line_devices import serving


@pytest.fixture(autouse=True)
def lock_dir(tmp_path, monkeypatch):
    """The ports' lock files in the test's own folder (the holder processes inherit it)."""
    folder = tmp_path / "locks"
    monkeypatch.setenv("GONIO_LOCK_DIR", str(folder))
    return folder


def test_a_second_process_is_refused_in_one_line_naming_the_holder_and_nothing_is_sent(lock_dir):
    with serving(Keithley6485Emulator(lambda now: 1e-9)) as emu:
        with holding(f"from drivers.keithley6485 import Keithley6485\nm = Keithley6485({emu.port!r})") as proc:
            with pytest.raises(Busy) as refused:
                Keithley6485(emu.port)
            message = str(refused.value)
            assert "\n" not in message and f"in use by PID {proc.pid} (" in message and " since " in message
            assert "keithley6485" in message and emu.port in message and "nothing was sent" in message
            assert refused.value.holder.pid == proc.pid
            assert emu.exchanges == []  # neither process sent a byte: the holder only opened the port
            # the lock file lives in the per-user folder, named after the port's real path, with the holder in it
            assert port_lock_path(emu.port).parent == lock_dir and holder(port_lock_path(emu.port)).pid == proc.pid
        with Keithley6485(emu.port) as meter:  # the holder let go: the port is free
            assert "6485" in meter.identify(HANG_S)


def test_a_pty_symlink_and_its_target_are_one_port(tmp_path):
    with serving(Keithley6485Emulator(lambda now: 1e-9)) as emu:
        link = tmp_path / "ttyMETER"
        link.symlink_to(emu.port)
        with holding(f"from drivers.keithley6485 import Keithley6485\nm = Keithley6485({str(link)!r})") as proc:
            with pytest.raises(Busy, match=f"PID {proc.pid} "):
                Keithley6485(emu.port)
        assert emu.exchanges == []


def test_the_lock_dies_with_its_process_even_killed(lock_dir):
    with serving(Keithley6485Emulator(lambda now: 1e-9)) as emu:
        with holding(f"from drivers.keithley6485 import Keithley6485\nm = Keithley6485({emu.port!r})") as proc:
            os.kill(proc.pid, signal.SIGKILL)  # no cleanup of any kind
            proc.wait(HANG_S)
            path = port_lock_path(emu.port)
            assert path.exists() and holder(path) is None  # its file remains, nobody holds it
            assert left_behind(path).pid == proc.pid       # and it still says who was cut short
            with Keithley6485(emu.port) as meter:
                assert "6485" in meter.identify(HANG_S)
            assert not path.exists()  # a holder that lets go removes its file


def test_a_dynamixel_bus_held_by_another_process_is_refused_before_any_packet():
    clock = VirtualClock()
    with two_servos(clock) as emu:
        code = f"""
            from drivers.dynamixel import DynamixelBus
            from tests.drivers.dynamixel_bench import SERVOS, axis_config
            bus = DynamixelBus({emu.port!r}, {BAUD}, [axis_config("zenith", 1), axis_config("azimuth", 2, SERVOS[2])])
        """
        with holding(code) as proc:  # a bus configured by the holder: torque on, goal := present
            torque = {i: emu.peek(i, "Torque Enable") for i in SERVOS}
            position = {i: emu.peek(i, "Present Position") for i in SERVOS}
            packets = emu.stats()["packets_in"]
            with pytest.raises(Busy, match=f"dynamixel bus {emu.port}: in use by PID {proc.pid} "):
                DynamixelBus(emu.port, BAUD, [axis_config("zenith", 1), axis_config("azimuth", 2, SERVOS[2])],
                             clock=clock)
            assert emu.stats()["packets_in"] == packets  # not one packet from the refused process
            assert {i: emu.peek(i, "Torque Enable") for i in SERVOS} == torque == {1: 1, 2: 1}
            assert {i: emu.peek(i, "Present Position") for i in SERVOS} == position


def test_holds_within_one_process_are_counted(lock_dir):
    lock_dir.mkdir()
    path = lock_dir / "x.lock"
    first = hold(path, "thing")
    second = hold(path, "thing")  # the same process again: no refusal
    first.release()
    assert holder(path).pid == os.getpid()  # one hold left: still held
    with holding(f"from drivers.ownership import Busy, hold\ntry:\n    hold({str(path)!r}, 'thing')\n"
                 "except Busy:\n    pass\nelse:\n    raise SystemExit('not refused')"):
        pass  # the other process was refused (it exits 1 otherwise, failing holding())
    second.release()
    second.release()  # idempotent
    assert holder(path) is None and not path.exists()


def test_a_url_port_without_a_device_takes_no_lock():
    assert port_lock_path("loop://") is None and port_lock_path("socket://localhost:7777") is None
    assert port_lock_path("spy:///dev/ttyUSB0?file=x.txt") == port_lock_path("/dev/ttyUSB0")
    with hold_port("loop://", "loop"), hold_port("loop://", "loop"):
        pass
