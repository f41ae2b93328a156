"""A rig's simulated twin (simulator/bench.py): the rig file's simulated options become the photocell
and lamp models, a real rig's dry run keeps its kinematics, limits and geometry and replaces only its
drivers, and the devices share one world and one clock."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from drivers.errors import DeviceError
from drivers.rig import parse_rig
from simulator.bench import SCRATCH_PREFIX, lamp_model, photocell_model, simulated_devices, simulated_world
from simulator.camera import SimulatedCamera
from simulator.clock import VirtualClock
from simulator.devices import LampModel, SimulatedAxisGroup, SimulatedLight, SimulatedPhotocell
from simulator.photocell import PhotocellModel

from ..drivers.rig_examples import GEOMETRY, RIG

DEMO_RIG = (Path(__file__).resolve().parents[2] / "acquisition" / "defaults" / "demo_rig.toml").read_text()


def rig(text: str, **replace: str):
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return parse_rig(tomllib.loads(text), "rig.toml")


SIMULATED_DETECTOR = ('[detector]\ndriver = "simulated"\n',
                      '[detector]\ndriver = "simulated"\nresponsivity_a_per_w = 0.3\nintegration_s = 0.1\nrange = 2e-6\n')
SIMULATED_LIGHT = ('[light]\ndriver = "simulated"\ndrift_per_hour = 0.02\n',
                   '[light]\ndriver = "simulated"\nintensity_w_sr = 2.5\nwarmup_deficit = 0.1\nswitchable = false\n')


def test_the_simulated_detector_s_options_are_the_photocell_s_and_the_rest_its_defaults():
    r = rig(DEMO_RIG, **dict([SIMULATED_DETECTOR]))
    assert photocell_model(r) == PhotocellModel(responsivity_a_per_w=0.3, integration_s=0.1, range_a=2e-6)
    assert photocell_model(rig(DEMO_RIG)) == PhotocellModel()  # range "auto": auto ranging


def test_the_simulated_lamp_s_options_are_the_lamp_s():
    r = rig(DEMO_RIG, **dict([SIMULATED_LIGHT]))
    assert lamp_model(r) == LampModel(intensity_w_sr=2.5, warmup_deficit=0.1)  # switchable is the switch's
    assert lamp_model(rig(DEMO_RIG)) == LampModel(drift_per_hour=0.02)


def test_a_real_rig_s_dry_run_takes_its_axes_and_geometry_and_only_model_defaults():
    real = rig(RIG + GEOMETRY)  # a Keithley and a serial shutter on real ports
    assert photocell_model(real) == PhotocellModel() and lamp_model(real) == LampModel()  # nplc is no photocell option
    clock = VirtualClock(start_s=5.0)
    world, axes, detector, light = simulated_devices(real, clock)
    assert world.clock is clock and world.kinematics == "two-arm"
    assert world.axes == real.axes and world.geometry == real.geometry
    assert world.joints == {name: cfg.park_deg for name, cfg in real.axes.items()}
    assert world.sample.model.__class__.__name__ == "Lambert" and world.sample.seed == 3
    assert isinstance(axes, SimulatedAxisGroup) and isinstance(detector, SimulatedPhotocell)
    assert isinstance(light, SimulatedLight) and light.switchable  # a shutter can close
    assert axes.world is detector.world is light.world is world
    light.off()
    assert not world.light_on


def test_an_always_on_lamp_or_one_declared_unswitchable_cannot_be_switched_off():
    always_on = rig(RIG, **{'[light]\ndriver = "serial-shutter"\nport = "/dev/ttyUSB2"\n': '[light]\ndriver = "always-on"\n'})
    for r in (always_on, rig(DEMO_RIG, **dict([SIMULATED_LIGHT]))):
        world, _, _, light = simulated_devices(r)
        assert not light.switchable
        with pytest.raises(DeviceError, match="cannot be switched off"):
            light.off()
        assert world.light_on


def test_each_world_has_its_own_clock_unless_one_is_given():
    r = rig(DEMO_RIG)
    a, b = simulated_world(r), simulated_world(r)
    assert a.clock is not b.clock
    a.clock.sleep(1.0)
    assert b.clock.now() == 0.0


def test_a_camera_detector_is_a_simulated_camera_on_the_arm_writing_where_it_is_told(tmp_path):
    camera_rig = rig(DEMO_RIG, **{'[detector]\ndriver = "simulated"\n':
                                  '[detector]\ndriver = "simulated-camera"\nwidth = 64\nheight = 48\nfocal_px = 200.0\n'})
    world, _, camera, _ = simulated_devices(camera_rig, capture_folder=tmp_path / "raw")
    assert isinstance(camera, SimulatedCamera) and camera.folder == tmp_path / "raw"
    assert (camera.intrinsics.width, camera.intrinsics.height, camera.intrinsics.fx) == (64, 48, 200.0)
    _, _, scratch, _ = simulated_devices(camera_rig)
    try:
        assert scratch.folder.name.startswith(SCRATCH_PREFIX) and scratch.folder.is_dir()
    finally:
        scratch.folder.rmdir()
