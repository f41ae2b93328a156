"""Drivers describe their own timing (drivers.detector_timing, drivers.roles.DetectorTiming).

The values are the planner's and the fly plan's as they were keyed by driver name
(acquisition/planner.py READOUT_S and meter_integration_s, acquisition/scans/fly.py
STREAMING_DRIVERS, reading_interval_s and transfer_s_per_reading): the same floats, so no
estimate moves by a bit. The meters' timing is checked against the drivers on emulated meters
over real ptys.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import subprocess
import sys
import tomllib

import pytest

from drivers.detector_timing import detector_timing
from drivers.keithley6485 import Keithley6485
from drivers.newport1830c import Newport1830C, integration_window_s
from drivers.rig import CAMERA_DRIVERS, DETECTOR_DRIVERS, DeviceConfig, parse_rig
from simulator.clock import VirtualClock
from simulator.emulators.keithley6485 import Keithley6485Emulator
from simulator.emulators.newport1830c import Newport1830CEmulator

from ..waiting import REPLY_S
from .line_devices import closing_quietly, serving
from .rig_examples import RIG

#: acquisition/planner.py's READOUT_S before the drivers described themselves.
READOUT_S = {"keithley6485": 0.01, "newport1830c": 0.1, "opencv": 0.05, "raw-tether": 1.5, "simulated": 0.005,
             "simulated-camera": 0.05}
#: acquisition/scans/fly.py's STREAMING_DRIVERS' keys.
STREAMING = {"simulated", "keithley6485", "newport1830c"}
#: A [detector] table per driver, as a rig file gives it.
DETECTOR_TABLES = {
    "keithley6485": 'driver = "keithley6485"\nport = "/dev/ttyUSB1"',
    "newport1830c": 'driver = "newport1830c"\nport = "/dev/ttyUSB1"',
    "opencv": 'driver = "opencv"\ndevice = 0',
    "raw-tether": 'driver = "raw-tether"\nfolder = "/tmp/raws"',
    "simulated": 'driver = "simulated"',
    "simulated-camera": 'driver = "simulated-camera"',
}


def rig_detector(table: str) -> DeviceConfig:
    """The [detector] of the example rig with ``table`` instead of its own, as the rig file reads it."""
    head, _, _ = RIG.partition("[detector]")
    rig = parse_rig(tomllib.loads(f"{head}[detector]\n{table}\n"), "rig.toml")
    assert rig.detector is not None
    return rig.detector


def test_every_detector_driver_of_the_rig_file_has_a_timing():
    assert set(DETECTOR_DRIVERS) == set(READOUT_S) == set(DETECTOR_TABLES)
    for driver in DETECTOR_DRIVERS:
        detector_timing(DeviceConfig(driver, {}))


@pytest.mark.parametrize("driver", sorted(READOUT_S))
def test_readout_streaming_and_camera_are_the_tables_of_before(driver):
    for dev in (rig_detector(DETECTOR_TABLES[driver]), DeviceConfig(driver, {})):  # options filled in, or none
        t = detector_timing(dev)
        assert t.readout_s == READOUT_S[driver]
        assert t.streams_buffered == (driver in STREAMING)
        assert t.camera == (driver in CAMERA_DRIVERS)


def test_no_detector_reads_nothing_out_and_integrates_the_exposure():
    t = detector_timing(None)
    assert (t.readout_s, t.readback_s_per_reading, t.streams_buffered, t.camera) == (0.0, 0.0, False, False)
    assert t.integration_s(0.3) == 0.3 and t.integration_limits_s() is None


def test_an_unknown_driver_is_named():
    with pytest.raises(ValueError, match="'keithley2400' has no timing: expected one of keithley6485, "):
        detector_timing(DeviceConfig("keithley2400", {}))


@pytest.mark.parametrize("driver", ["simulated", "simulated-camera"])
def test_the_simulated_detectors_take_their_readout_option(driver):
    assert detector_timing(rig_detector(f'{DETECTOR_TABLES[driver]}\nreadout_s = 0.02')).readout_s == 0.02
    assert detector_timing(DeviceConfig(driver, {"readout_s": 0})).readout_s == 0.0  # none is a readout too
    assert detector_timing(DeviceConfig(driver, {"readout_s": None})).readout_s == READOUT_S[driver]


def test_the_simulated_readout_defaults_are_the_simulators():
    from simulator.camera import SimulatedCamera
    from simulator.photocell import PhotocellModel

    photocell = {f.name: f.default for f in dataclasses.fields(PhotocellModel)}["readout_s"]
    assert detector_timing(DeviceConfig("simulated", {})).readout_s == photocell
    camera = inspect.signature(SimulatedCamera.__init__).parameters["readout_s"].default
    assert detector_timing(DeviceConfig("simulated-camera", {})).readout_s == camera


@pytest.mark.parametrize("exposure_s", [0.04, 0.1, 0.16, 0.5, 0.64])
def test_a_newport_integrates_over_its_filter_window(exposure_s):
    t = detector_timing(rig_detector(DETECTOR_TABLES["newport1830c"]))
    assert t.integration_s(exposure_s) == integration_window_s(exposure_s, 0.04)
    assert t.integration_limits_s() == (0.04, 0.64)
    slow = detector_timing(rig_detector(DETECTOR_TABLES["newport1830c"] + "\nsample_period_s = 0.05"))
    assert slow.integration_s(0.5) == 4 * 0.05 and slow.integration_limits_s() == (0.05, 16 * 0.05)


def test_the_others_integrate_the_exposure_and_only_meters_have_limits():
    for driver in ("keithley6485", "opencv", "raw-tether", "simulated", "simulated-camera"):
        assert detector_timing(DeviceConfig(driver, {})).integration_s(0.0375) == 0.0375, driver
    assert detector_timing(DeviceConfig("keithley6485", {})).integration_limits_s() == (0.01 / 50, 50 / 50)
    assert detector_timing(DeviceConfig("keithley6485", {"line_frequency_hz": 60})).integration_limits_s() == (0.01 / 60, 60 / 60)
    for driver in ("opencv", "raw-tether", "simulated", "simulated-camera"):
        assert detector_timing(DeviceConfig(driver, {})).integration_limits_s() is None, driver


def test_reading_intervals_as_the_fly_plan_computed_them():
    sim = detector_timing(DeviceConfig("simulated", {}))
    assert sim.reading_interval_s(0.02) == 0.02 + 0.005  # back to back: integration + readout
    assert detector_timing(DeviceConfig("simulated", {"readout_s": 0.0})).reading_interval_s(0.02) == 0.02
    assert detector_timing(DeviceConfig("simulated-camera", {})).reading_interval_s(0.1) == 0.1 + 0.05
    keithley = detector_timing(DeviceConfig("keithley6485", {}))
    # a timer: the window and a millisecond, rounded up to whole ms (an exact ms stays)
    assert keithley.reading_interval_s(0.02) == 0.021
    assert keithley.reading_interval_s(0.0205) == 0.022
    assert keithley.reading_interval_s(1 / 60) == math.ceil((1 / 60 + 0.001) * 1000 - 1e-9) / 1000 == 0.018
    newport = detector_timing(DeviceConfig("newport1830c", {}))
    assert newport.reading_interval_s(0.5) == 0.161  # the medium filter's 0.16 s window


@pytest.mark.parametrize("baudrate", [9600, 57600])
def test_a_keithleys_buffer_read_back_costs_its_bytes_at_the_baud_rate(baudrate):
    t = detector_timing(rig_detector(f'{DETECTOR_TABLES["keithley6485"]}\nbaudrate = {baudrate}'))
    assert t.readback_s_per_reading == 43 * 10 / baudrate  # fly.transfer_s_per_reading's, bit for bit
    assert t.trigger_latency_s == 5 * 10 / baudrate  # INIT and its LF
    others = [detector_timing(DeviceConfig(d, {})).readback_s_per_reading for d in READOUT_S if d != "keithley6485"]
    assert others == [0.0] * 5


def test_57600_baud_reads_a_keithleys_buffer_back_six_times_faster():
    slow = detector_timing(DeviceConfig("keithley6485", {"baudrate": 9600}))
    fast = detector_timing(DeviceConfig("keithley6485", {"baudrate": 57600}))
    assert slow.readback_s_per_reading == pytest.approx(0.0448, abs=1e-4)
    assert fast.readback_s_per_reading == pytest.approx(slow.readback_s_per_reading / 6, rel=1e-15)


def test_the_streaming_classes_take_buffered_readings():
    for cls in (Keithley6485, Newport1830C):
        assert callable(getattr(cls, "read_buffered", None))


def test_the_lookup_opens_nothing_and_loads_nothing_heavy():
    probe = ("import sys\nfrom drivers.detector_timing import detector_timing\nfrom drivers.rig import DeviceConfig\n"
             f"for d in {sorted(READOUT_S)!r}:\n"
             "    detector_timing(DeviceConfig(d, {'port': '/dev/nonexistent'})).reading_interval_s(0.1)\n"
             "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))\n")
    loaded = set(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout.split())
    assert not loaded & {"numpy", "cv2", "rawpy", "scipy", "simulator", "acquisition"}


# -- against the drivers, on emulated meters ---------------------------------------------------
@pytest.mark.parametrize("exposure_s", [0.05, 0.2, 0.5, 0.8])
def test_a_newports_integration_is_what_its_driver_sets(exposure_s):
    clock = VirtualClock()
    t = detector_timing(DeviceConfig("newport1830c", {"sample_period_s": 0.05}))
    with serving(Newport1830CEmulator(lambda now_s: 1e-6, clock=clock, sample_period_s=0.05)) as emu, \
            closing_quietly(Newport1830C(emu.port, timeout_s=REPLY_S, clock=clock, sample_period_s=0.05)) as meter:
        assert meter.set_integration_s(exposure_s) == t.integration_s(exposure_s)
        assert meter.integration_limits_s() == t.integration_limits_s()


@pytest.mark.parametrize("baudrate", [9600, 57600])
def test_a_keithleys_first_window_starts_its_trigger_latency_after_init(baudrate):
    clock = VirtualClock()
    t = detector_timing(DeviceConfig("keithley6485", {"baudrate": baudrate, "line_frequency_hz": 60}))
    with serving(Keithley6485Emulator(lambda now_s: 1e-7, clock=clock)) as emu, \
            closing_quietly(Keithley6485(emu.port, baudrate=baudrate, timeout_s=REPLY_S, clock=clock,
                                         line_frequency_hz=60)) as meter:
        meter.set_zero_check(False)
        integration = meter.set_integration_s(0.05)
        assert integration == t.integration_s(0.05)
        assert meter.integration_limits_s() == t.integration_limits_s()
        got = meter.read_buffered(3, t.reading_interval_s(0.05))
    assert got.t0_s - got.host_time_s == pytest.approx(t.trigger_latency_s + integration, rel=1e-12)
    assert got.time_uncertainty_s == t.trigger_latency_s
