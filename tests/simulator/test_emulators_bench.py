"""The virtual bench (simulator/emulators/bench.py): an emulator on a pty for every serial device a rig
names, a copy of the rig pointing at them, servos at their park positions, and the meter fed by the
simulated photocell through the shutter; the real drivers talk to it."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import pytest

from drivers.dynamixel import DynamixelBus
from drivers.dynamixel.control_table import BAUD_RATES, MODELS
from drivers.dynamixel.units import angle_to_ticks, ticks_to_angle
from drivers.keithley6485 import Keithley6485
from drivers.light import SerialShutter
from drivers.rig import parse_rig
from simulator.clock import VirtualClock
from simulator.emulators.bench import EmulatedBench
from simulator.emulators.keithley6485 import Keithley6485Emulator
from simulator.emulators.newport1830c import Newport1830CEmulator
from simulator.emulators.shutter import ShutterEmulator

from ..drivers.rig_examples import GEOMETRY, RIG
from ..waiting import REPLY_S


@pytest.fixture(autouse=True)
def lock_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("GONIO_LOCK_DIR", str(tmp_path / "locks"))


def rig(**replace_text: str):
    text = RIG + GEOMETRY
    for old, new in replace_text.items():
        assert old in text, old
        text = text.replace(old, new)
    return parse_rig(tomllib.loads(text), "rig.toml")


@pytest.fixture
def clock():
    return VirtualClock()


def test_every_serial_device_gets_an_emulator_and_the_rig_copy_points_at_them(clock):
    source = rig()
    with EmulatedBench(source, clock=clock, physics=False) as bench:
        assert set(bench.buses) == {"main"}
        assert isinstance(bench.detector, Keithley6485Emulator) and isinstance(bench.light, ShutterEmulator)
        assert bench.ports == {"bus.main": bench.buses["main"].port, "detector": bench.detector.port,
                               "light": bench.light.port}
        assert bench.rig.serial_ports() == bench.ports
        assert source.buses["main"].port == "/dev/ttyUSB0"  # the rig it was given is left as it was
        assert bench.rig.axes == source.axes and bench.rig.geometry == source.geometry


def test_one_servo_per_axis_of_its_model_at_the_bus_s_baud_and_its_park_position(clock):
    source = rig()
    with EmulatedBench(source, clock=clock, physics=False) as bench:
        emu = bench.buses["main"]
        code = {bps: c for c, bps in BAUD_RATES.items()}[57600]
        for axis in source.axes.values():
            assert emu.peek(axis.id, "Model Number") == MODELS[axis.model].number
            assert emu.peek(axis.id, "Baud Rate") == code
            assert emu.peek(axis.id, "Present Position") == angle_to_ticks(axis, axis.park_deg)
        parked = {name: ticks_to_angle(a, angle_to_ticks(a, a.park_deg)) for name, a in source.axes.items()}
        assert bench.joints_deg() == parked
        assert parked["light_zenith"] == pytest.approx(10.0, abs=0.5 * 360 / 4096 / 2.0)  # half a tick, geared 2:1


def test_the_real_drivers_open_on_the_copy_and_move_read_and_switch(clock):
    with EmulatedBench(rig(), clock=clock) as bench:
        with DynamixelBus(bench.rig.buses["main"].port, 57600, list(bench.rig.axes.values()), clock=clock) as bus:
            bus.move({"detector_zenith": 30.0}, timeout_s=REPLY_S)
            assert bench.joints_deg()["detector_zenith"] == pytest.approx(30.0, abs=0.1)
        o = bench.rig.light.options
        with SerialShutter(o["port"], timeout_s=REPLY_S, clock=clock) as shutter:
            shutter.on(REPLY_S)
            assert bench.light.state == "OPEN"
            with Keithley6485(bench.rig.detector.options["port"], timeout_s=REPLY_S, clock=clock) as meter:
                meter.set_zero_check(False, REPLY_S)
                assert meter.read(REPLY_S).value > 1e-9  # the lit Lambert sample, through the real framing
            shutter.off(REPLY_S)


def test_the_meter_s_input_is_the_photocell_s_only_with_physics_and_with_the_shutter_open(clock):
    source = rig()
    with EmulatedBench(source, clock=clock) as bench:
        assert bench.light.state == "CLOSED"  # power-on state: dark
        assert bench.irradiance_w_m2(clock.now()) == 0.0
        lit = bench.irradiance_w_m2(clock.now(), light_on=True)
        assert lit == pytest.approx(1.0 / source.geometry.light_distance_m**2)  # the default lamp, 1 W/sr
        dark = bench._reading(clock.now())
        bench.light.state = "OPEN"
        assert bench.irradiance_w_m2(clock.now()) == lit
        assert bench._reading(clock.now()) > 1000 * abs(dark)
    with EmulatedBench(source, clock=clock, physics=False) as bench:
        bench.light.state = "OPEN"
        assert bench._reading(clock.now()) == 0.0


def test_a_newport_gets_the_rig_s_sample_period_and_a_simulated_bus_no_emulator(clock):
    newport = rig(**{'driver = "keithley6485"\nport = "/dev/ttyUSB1"\nbaudrate = 9600\nnplc = 1.0\n':
                     'driver = "newport1830c"\nport = "/dev/ttyUSB1"\nsample_period_s = 0.08\n'})
    with EmulatedBench(newport, clock=clock, physics=False) as bench:
        assert isinstance(bench.detector, Newport1830CEmulator) and bench.detector.sample_period_s == 0.08
    simulated_bus = replace(newport, buses={"main": replace(newport.buses["main"], driver="simulated")})
    with EmulatedBench(simulated_bus, clock=clock, physics=False) as bench:
        assert bench.buses == {} and "bus.main" not in bench.ports


def test_closing_stops_every_emulator(clock):
    bench = EmulatedBench(rig(), clock=clock, physics=False)
    emulators = [*bench.buses.values(), bench.detector, bench.light]
    bench.close()
    assert not any(e._thread.is_alive() for e in emulators)
