"""acquisition.run.bench_status: ``gonio status --rig``'s look at the meter and the light through
the real drivers on the emulated bench asks only queries and leaves both as they were (zero
check, shutter); a port another process holds is reported as that process's; simulated devices
and rigs without a detector or a light."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import pytest

from acquisition.run.bench_status import describe_detector, describe_light
from drivers.ownership import Busy
from drivers.rig import DeviceConfig, load_rig, parse_rig
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG
from ..holders import holding
from .test_fly_emulated import NEWPORT, rig_with
from .test_manual import SIM_RIG


@pytest.fixture
def emulated():
    with EmulatedBench(parse_rig(tomllib.loads(RIG + GEOMETRY), "rig.toml")) as bench:
        yield bench


def commands(emulator) -> list[str]:
    return [e.command for e in emulator.exchanges]


def test_a_keithley_with_its_zero_check_on_is_identified_and_left_shunted(emulated):
    assert emulated.detector.zero_check  # as the meter powers up
    text = describe_detector(emulated.rig)
    assert text.startswith("KEITHLEY INSTRUMENTS INC.,MODEL 6485") and "zero check on (input shunted)" in text
    assert commands(emulated.detector) == ["*IDN?", "SYST:ZCH?"]  # no reading: it would need the check off
    assert emulated.detector.zero_check


def test_a_keithley_set_up_for_readings_gives_one_and_keeps_its_settings(emulated):
    meter = emulated.detector
    meter.zero_check = False  # as a run or gonio read leaves it
    settings = (meter.nplc, meter.auto_range, meter.zero_correct)  # (with auto range on, its range follows the input)
    text = describe_detector(emulated.rig)
    assert text.startswith("KEITHLEY") and "; one reading " in text and text.endswith(" A")
    assert all(c.endswith("?") for c in commands(meter)), commands(meter)  # queries only: nothing set
    assert not meter.zero_check and (meter.nplc, meter.auto_range, meter.zero_correct) == settings


def test_a_newport_is_identified_with_queries_only():
    with EmulatedBench(rig_with(NEWPORT)) as bench:
        text = describe_detector(bench.rig)
        assert text and "; one reading" not in text  # a reading would clear its status and select watts
        assert all(c.endswith("?") for c in commands(bench.detector)), commands(bench.detector)


@pytest.mark.parametrize("state, said", [("CLOSED", "off"), ("OPEN", "on")])
def test_the_shutter_says_its_state_and_keeps_it(emulated, state, said):
    emulated.light.state = state
    assert describe_light(emulated.rig) == said
    assert emulated.light.state == state  # released as it was: not closed as a run's close would


def test_a_meter_port_another_process_holds_is_reported_as_that_process(emulated):
    port = emulated.rig.detector.options["port"]
    code = f"""
        from drivers.ownership import hold_port
        hold_port({port!r}, "detector").__enter__()
    """
    with holding(code) as proc:
        with pytest.raises(Busy, match=rf"in use by PID {proc.pid}\b"):
            describe_detector(emulated.rig)
    assert commands(emulated.detector) == []  # refused before anything was sent


def test_simulated_devices_and_missing_ones():
    rig = load_rig(SIM_RIG)
    assert "; one reading " in describe_detector(rig)
    assert describe_light(rig) in ("on", "off")
    assert describe_light(replace(rig, light=DeviceConfig("always-on"))) == "always on (no shutter)"
    with pytest.raises(ValueError, match=rf"^{rig.path}: the rig has no \[detector\]$"):
        describe_detector(replace(rig, detector=None))
    with pytest.raises(ValueError, match=rf"^{rig.path}: the rig has no \[light\]$"):
        describe_light(replace(rig, light=None))
