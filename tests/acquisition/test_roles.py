"""Every detector, real or simulated, is the role it is asked for by type (drivers.roles):
a meter is a Detector (and Integrating), a camera a Camera, never both."""

from pathlib import Path

import pytest

from acquisition.run.bench import open_bench
from drivers.rig import load_rig
from drivers.roles import Camera, Detector, Integrating

ROOT = Path(__file__).resolve().parents[2]


def methods(protocol) -> set[str]:
    return {m for m in protocol.__dict__ if not m.startswith("_") and callable(protocol.__dict__[m])} | {"close"}


def meters():
    from drivers.keithley6485 import Keithley6485
    from drivers.newport1830c import Newport1830C
    from simulator.devices import SimulatedPhotocell

    return [Keithley6485, Newport1830C, SimulatedPhotocell]


def cameras():
    from drivers.cameras import GPhoto2Camera, OpenCVCamera, RawFolderCamera
    from simulator.camera import SimulatedCamera

    return [OpenCVCamera, GPhoto2Camera, RawFolderCamera, SimulatedCamera]


@pytest.mark.parametrize("cls", meters(), ids=lambda c: c.__name__)
def test_every_meter_is_an_integrating_detector_and_no_camera(cls):
    assert all(hasattr(cls, m) for m in methods(Detector) | methods(Integrating))
    assert not all(hasattr(cls, m) for m in methods(Camera))


@pytest.mark.parametrize("cls", cameras(), ids=lambda c: c.__name__)
def test_every_camera_is_a_camera_and_no_detector(cls):
    assert all(hasattr(cls, m) for m in methods(Camera))
    assert not all(hasattr(cls, m) for m in methods(Detector))
    assert not all(hasattr(cls, m) for m in methods(Integrating))


def test_a_simulated_bench_answers_by_type(tmp_path):
    with open_bench(load_rig(ROOT / "examples" / "bench_rig.toml"), simulate=True, axes=False) as bench:
        assert isinstance(bench.detector, Detector) and isinstance(bench.detector, Integrating)
        assert not isinstance(bench.detector, Camera)


def test_the_dynamixel_bus_reports_its_servos_and_the_simulated_axes_do_not():
    from drivers.dynamixel import DynamixelBus
    from drivers.roles import ReportsServoStatus
    from simulator.devices import SimulatedAxisGroup

    assert hasattr(DynamixelBus, "status") and not hasattr(SimulatedAxisGroup, "status")
    with open_bench(load_rig(ROOT / "examples" / "bench_rig.toml"), simulate=True) as bench:
        assert not isinstance(bench.axes, ReportsServoStatus)


@pytest.mark.parametrize("cls", meters()[:2], ids=lambda c: c.__name__)
def test_both_real_meters_stream_buffered_readings_for_fly_scans(cls):
    from drivers.roles import BufferedDetector

    assert issubclass(cls, BufferedDetector)
