"""Role contracts: every :class:`~drivers.roles.Detector` and :class:`~drivers.roles.LightSource`.

One set of tests, parametrized over implementations. To add one (e.g. a simulated detector
fed by the gantry's world model), write a factory — a context manager yielding a
:class:`DetectorRig` or :class:`LightRig` that owns and finally closes everything it
opened — and append it to :data:`DETECTORS` or :data:`LIGHTS`. Capabilities a device does
not have (``drop_next_reply`` for devices without a wire) are None, and the tests that need
them skip.

The hardware tests at the end run only with ``--hardware RIG.toml`` (tests/conftest.py);
they open the ``[detector]`` and ``[light]`` of that rig file (:func:`drivers.rig.load_rig`),
with its options: a meter on the rig's ``line_frequency_hz`` or ``sample_period_s``.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass
from typing import Callable, Iterator

import pytest

from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, OverRangeError
from drivers.keithley6485 import Keithley6485
from drivers.light import AlwaysOnLight, SerialShutter
from drivers.newport1830c import Newport1830C
from drivers.rig import DeviceConfig, load_rig
from drivers.roles import Detector, Integrating, LightSource, Reading
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator
from simulator.emulators.newport1830c import Newport1830CEmulator
from simulator.emulators.shutter import ShutterEmulator

from ..numerics import EPS64
from ..waiting import REPLY_S
from .line_devices import closing_quietly


@dataclass
class DetectorRig:
    """A detector under test plus the handle on what it sees.

    ``set_signal(x)`` sets the true input in ``unit``; ``in_range`` must read back within
    ``rel_tol``; ``over_range`` must raise OverRangeError.
    """

    device: Detector
    unit: str
    set_signal: Callable[[float], None]
    in_range: float
    over_range: float
    rel_tol: float = 1e-3
    drop_next_reply: Callable[[], None] | None = None


@dataclass
class LightRig:
    """A light under test; ``physically_on()`` tells whether light really reaches the sample."""

    device: LightSource
    can_switch_off: bool
    physically_on: Callable[[], bool]


# -- implementations -------------------------------------------------------------------------------
@contextlib.contextmanager
def keithley6485_rig() -> Iterator[DetectorRig]:
    clock = VirtualClock()
    signal = {"A": 0.0}
    with Keithley6485Emulator(lambda now_s: signal["A"], clock=clock, offset_a=2e-12) as emu:
        dev = Keithley6485(emu.port, timeout_s=REPLY_S, clock=clock, name="contract-pa")
        with closing_quietly(dev):
            dev.zero_correct(timeout_s=REPLY_S)
            yield DetectorRig(dev, "A", lambda x: signal.__setitem__("A", x), in_range=1.234567e-7, over_range=1.0,
                              rel_tol=1e-6, drop_next_reply=emu.drop_next_reply)
        assert not emu.internal_errors


@contextlib.contextmanager
def newport1830c_rig() -> Iterator[DetectorRig]:
    clock = VirtualClock()
    signal = {"W": 0.0}
    with Newport1830CEmulator(lambda now_s: signal["W"], clock=clock) as emu:
        dev = Newport1830C(emu.port, timeout_s=REPLY_S, clock=clock, name="contract-pm")
        with closing_quietly(dev):
            yield DetectorRig(dev, "W", lambda x: signal.__setitem__("W", x), in_range=3.21e-6, over_range=1.0,
                              rel_tol=1e-3, drop_next_reply=emu.drop_next_reply)
        assert not emu.internal_errors


@contextlib.contextmanager
def always_on_rig() -> Iterator[LightRig]:
    dev = AlwaysOnLight("contract-lamp")
    with closing_quietly(dev):
        yield LightRig(dev, can_switch_off=False, physically_on=lambda: True)


@contextlib.contextmanager
def serial_shutter_rig() -> Iterator[LightRig]:
    clock = VirtualClock()
    with ShutterEmulator(clock=clock, move_s=0.2) as emu:
        dev = SerialShutter(emu.port, timeout_s=REPLY_S, clock=clock, name="contract-shutter")
        with closing_quietly(dev):
            yield LightRig(dev, can_switch_off=True, physically_on=lambda: emu.is_open)
        assert not emu.internal_errors


def _simulated_world():
    import tomllib

    from drivers.rig import parse_rig
    from simulator.bench import simulated_world

    from .rig_examples import RIG

    rig = parse_rig(tomllib.loads(RIG), "contract.toml")
    world = simulated_world(rig)
    world.joints.update({"light_zenith": 30.0, "detector_azimuth": 180.0, "detector_zenith": 30.0})
    return world


@contextlib.contextmanager
def simulated_photocell_rig() -> Iterator[DetectorRig]:
    from dataclasses import replace

    from simulator.devices import SimulatedPhotocell

    world = _simulated_world()
    dev = SimulatedPhotocell(world, name="contract-sim")
    with closing_quietly(dev):
        # the photocurrent is proportional to the lamp: set the lamp for the wanted current
        world.lamp = replace(world.lamp, intensity_w_sr=1.0)
        per_unit = dev.current_a()[0] - dev.cell.dark_current_a

        def set_signal(amps):
            world.lamp = replace(world.lamp, intensity_w_sr=(amps - dev.cell.dark_current_a) / per_unit)

        yield DetectorRig(dev, "A", set_signal, in_range=1.234567e-7, over_range=1.0, rel_tol=1e-2)


@contextlib.contextmanager
def simulated_light_rig() -> Iterator[LightRig]:
    from simulator.devices import SimulatedLight

    world = _simulated_world()
    dev = SimulatedLight(world, name="contract-sim-lamp")
    with closing_quietly(dev):
        yield LightRig(dev, can_switch_off=True, physically_on=lambda: world.light_on)


DETECTORS = [pytest.param(keithley6485_rig, id="keithley6485"), pytest.param(newport1830c_rig, id="newport1830c"),
             pytest.param(simulated_photocell_rig, id="simulated")]
LIGHTS = [pytest.param(always_on_rig, id="always-on"), pytest.param(serial_shutter_rig, id="serial-shutter"),
          pytest.param(simulated_light_rig, id="simulated")]


@pytest.fixture(params=DETECTORS)
def det(request) -> Iterator[DetectorRig]:
    with request.param() as rig:
        yield rig


@pytest.fixture(params=LIGHTS)
def light(request) -> Iterator[LightRig]:
    with request.param() as rig:
        yield rig


# -- Detector contract ---------------------------------------------------------------------------------
def test_detector_satisfies_the_role(det):
    assert isinstance(det.device, Detector)
    assert isinstance(det.device.name, str) and det.device.name


def test_detector_identifies(det):
    text = det.device.identify(timeout_s=REPLY_S)
    assert isinstance(text, str) and text.strip()


def test_detector_reads_the_signal_in_si_units(det):
    det.set_signal(det.in_range)
    r = det.device.read(timeout_s=REPLY_S)
    assert isinstance(r, Reading)
    assert r.unit == det.unit
    assert r.value == pytest.approx(det.in_range, rel=det.rel_tol)
    assert math.isfinite(r.time_s)


@pytest.mark.parametrize("fraction", [0.0, 0.01, 0.5, -0.001])
def test_detector_follows_the_signal(det, fraction):
    det.set_signal(det.in_range * fraction)
    expected = det.in_range * fraction
    assert det.device.read(timeout_s=REPLY_S).value == pytest.approx(expected, rel=det.rel_tol, abs=det.in_range * det.rel_tol * 1e-3)


def test_detector_reading_times_do_not_go_backwards(det):
    det.set_signal(det.in_range)
    times = [det.device.read(timeout_s=REPLY_S).time_s for _ in range(3)]
    assert times == sorted(times)


def test_detector_over_range_raises_then_recovers(det):
    det.set_signal(det.over_range)
    with pytest.raises(OverRangeError) as info:
        det.device.read(timeout_s=REPLY_S)
    assert det.device.name in str(info.value) and "range" in str(info.value)
    det.set_signal(det.in_range)
    assert det.device.read(timeout_s=REPLY_S).value == pytest.approx(det.in_range, rel=det.rel_tol)


def test_detector_integration_time_is_set_and_refused_outside_its_range(det):
    """A campaign's exposure: every meter integrates over it (what it set, it returns)."""
    dev = det.device
    assert isinstance(dev, Integrating)
    got = dev.set_integration_s(0.1)
    assert got is None or 0 < got <= 0.1 * (1 + 1e-9)
    det.set_signal(det.in_range)
    assert dev.read(timeout_s=REPLY_S).value == pytest.approx(det.in_range, rel=det.rel_tol)
    with pytest.raises(LimitError, match=r"integration time -1 s is outside the limits"):
        dev.set_integration_s(-1.0)


def test_detector_lost_reply_times_out_within_the_timeout(det):
    if det.drop_next_reply is None:
        pytest.skip("this implementation has no wire to lose a reply on")
    det.set_signal(det.in_range)
    det.device.read(timeout_s=REPLY_S)
    det.drop_next_reply()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError):
        det.device.read(timeout_s=0.2)
    assert time.monotonic() - t0 < REPLY_S / 2  # its own timeout, not the device's default (REPLY_S)
    assert det.device.read(timeout_s=REPLY_S).value == pytest.approx(det.in_range, rel=det.rel_tol)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_detector_rejects_invalid_timeouts(det, bad):
    with pytest.raises(ValueError):
        det.device.read(timeout_s=bad)


def test_detector_context_manager_and_close(det):
    with det.device as d:
        assert d is det.device
    det.device.close()  # idempotent
    with pytest.raises(DeviceError):
        det.device.read(timeout_s=REPLY_S)


# -- LightSource contract ----------------------------------------------------------------------------------
def test_light_satisfies_the_role(light):
    assert isinstance(light.device, LightSource)
    assert isinstance(light.device.name, str) and light.device.name


def test_light_on(light):
    light.device.on(timeout_s=REPLY_S)
    light.device.on(timeout_s=REPLY_S)  # repeatable
    assert light.device.is_on(timeout_s=REPLY_S) is True
    assert light.physically_on()


def test_light_off_works_or_says_it_cannot(light):
    light.device.on()
    if light.can_switch_off:
        light.device.off(timeout_s=REPLY_S)
        light.device.off(timeout_s=REPLY_S)
        assert light.device.is_on() is False
        assert not light.physically_on()
    else:
        with pytest.raises(DeviceError, match="cannot be switched off"):
            light.device.off(timeout_s=REPLY_S)
        assert light.device.is_on() is True and light.physically_on()


def test_light_close_leaves_it_off_if_it_can_be(light):
    light.device.on()
    light.device.close()
    assert light.physically_on() is (not light.can_switch_off)
    light.device.close()  # idempotent


def test_light_context_manager(light):
    with light.device as d:
        assert d is light.device
        d.on()
    assert light.physically_on() is (not light.can_switch_off)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_light_rejects_invalid_timeouts(light, bad):
    with pytest.raises(ValueError):
        light.device.is_on(timeout_s=bad)


# -- on a real bench (opt in: --hardware RIG.toml, see tests/conftest.py) --------------------------------------
def _rig_device(hardware_rig: str, role: str, drivers: tuple[str, ...]):
    rig = load_rig(hardware_rig)
    dev = getattr(rig, role)
    if dev is None or dev.driver not in drivers:
        pytest.skip(f"{hardware_rig}: [{role}] is not one of {drivers}")
    return dev


def rig_meter(cfg: DeviceConfig, **kwargs) -> Keithley6485 | Newport1830C:
    """The meter of a rig's ``[detector]``, opened with the rig file's options — its timing
    too: the Keithley's ``line_frequency_hz``, the Newport's ``sample_period_s``."""
    o = cfg.options
    if cfg.driver == "keithley6485":
        return Keithley6485(o["port"], baudrate=o["baudrate"], timeout_s=o["timeout_s"],
                            line_frequency_hz=o["line_frequency_hz"], **kwargs)
    return Newport1830C(o["port"], baudrate=o["baudrate"], timeout_s=o["timeout_s"],
                        sample_period_s=o["sample_period_s"], **kwargs)


@pytest.mark.parametrize("detector, exposure_s, window_s", [
    ('driver = "keithley6485"\nport = "/dev/ttyUSB1"\nline_frequency_hz = 60\n', 0.1, 0.1),
    ('driver = "newport1830c"\nport = "/dev/ttyUSB1"\nsample_period_s = 0.1\n', 1.0, 0.4),
], ids=["keithley6485-60Hz", "newport1830c-0.1s"])
def test_the_hardware_tests_open_the_meter_with_the_rig_timing(detector, exposure_s, window_s):
    """What the hardware test below opens, here on the emulated bench of the same rig file."""
    import tomllib

    from drivers.rig import parse_rig
    from simulator.emulators.bench import EmulatedBench

    from .rig_examples import RIG

    block = RIG[RIG.index("[detector]"):RIG.index("[light]")]
    rig = parse_rig(tomllib.loads(RIG.replace(block, "[detector]\n" + detector + "\n")), "bench.toml")
    clock = VirtualClock()
    with EmulatedBench(rig, clock=clock, physics=False) as bench, \
            rig_meter(bench.rig.detector, clock=clock, name="bench detector") as dev:
        if isinstance(dev, Keithley6485):
            assert dev.line_frequency_hz == bench.detector.line_frequency_hz == 60
        else:
            assert dev.sample_period_s == bench.detector.sample_period_s == 0.1
        # one rounding: samples × period, or the NPLC read back / mains frequency
        assert dev.set_integration_s(exposure_s, timeout_s=REPLY_S) == pytest.approx(window_s, rel=EPS64)


@pytest.mark.hardware
def test_hardware_detector_identifies_and_reads(hardware_rig):
    cfg = _rig_device(hardware_rig, "detector", ("keithley6485", "newport1830c"))
    o = cfg.options
    with rig_meter(cfg, name="bench detector") as dev:
        assert dev.identify(timeout_s=2.0)
        if isinstance(dev, Keithley6485):
            dev.zero_correct(timeout_s=20.0)
            dev.set_nplc(o["nplc"])
        r = dev.read(timeout_s=5.0)
        assert r.unit == ("A" if cfg.driver == "keithley6485" else "W") and math.isfinite(r.value)


@pytest.mark.hardware
def test_hardware_light_switches(hardware_rig):
    cfg = _rig_device(hardware_rig, "light", ("always-on", "serial-shutter"))
    if cfg.driver == "always-on":
        light: LightSource = AlwaysOnLight("bench lamp")
    else:
        o = cfg.options
        light = SerialShutter(o["port"], baudrate=o["baudrate"], timeout_s=o["timeout_s"], settle_s=o["settle_s"], name="bench shutter")
    with light:
        light.on()
        assert light.is_on()
        if cfg.driver == "serial-shutter":
            light.off()
            assert not light.is_on()
