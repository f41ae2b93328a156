"""The white standard's measured reading (calibration.white_level): the net level and its error,
its table in a white calibration file, what it refuses, and which detector it belongs to. Used
by a campaign (white_mode = "calibration"): tests/acquisition/test_white_calibration_mode.py."""

import math

import pytest

from calibration.files import CalibrationError
from calibration.white_level import CONNECTION_OPTIONS, WhiteLevel, detector_identity
from drivers.config import ConfigError, Table
from drivers.rig import DeviceConfig

CONFIG = (0.0, 10.0, 180.0, 30.0)


def level(**changes) -> WhiteLevel:
    fields = dict(config_deg=CONFIG, reading=1.0e-7, reading_sem=3e-10, dark=2e-9, dark_sem=4e-10, unit="A",
                  detector="keithley6485 nplc=1", exposures_s=(0.02,), readings=50, measured_utc="2026-01-05T09:30:00Z")
    return WhiteLevel(**{**fields, **changes})


def test_the_net_level_and_its_standard_error():
    w = level()
    assert w.net == pytest.approx(9.8e-8, rel=1e-15)
    assert w.net_sem == pytest.approx(5e-10, rel=1e-15)  # the errors add in quadrature: 3-4-5
    assert (w.theta_i_deg, w.theta_o_deg) == (10.0, 30.0)


def test_the_table_round_trips():
    w = level(exposures_s=(0.01, 0.04, 0.16), unit="normalized/s", dark=0.0, dark_sem=0.0)
    back = WhiteLevel.from_table(Table(w.to_body(), "white.toml", "white.measured"))
    assert back == w


@pytest.mark.parametrize("changes, match", [
    (dict(reading=math.nan), "white level: reading nan is not finite"),
    (dict(dark_sem=math.inf), "white level: dark_sem inf is not finite"),
    (dict(reading=2e-9), r"the standard reads 2e-09 A, no more than the dark 2e-09 A: is the lamp on"),
    (dict(reading=-1e-7, dark=0.0), "the standard reads -1e-07 A, no more than the dark 0 A"),
])
def test_a_level_that_is_no_measurement_is_refused(changes, match):
    with pytest.raises(CalibrationError, match=match):
        level(**changes)


def test_a_bad_table_is_named_by_file_and_key():
    body = level().to_body()
    for bad in ([0.0, 10.0, 180.0], [0.0, 10.0, 180.0, "30"], [0.0, 10.0, 180.0, True]):
        with pytest.raises(ConfigError, match=r"^white\.toml: white\.measured\.config_deg: expected \[phi_i, theta_i, phi_o, "
                                              r"theta_o\] in degrees"):
            WhiteLevel.from_table(Table({**body, "config_deg": bad}, "white.toml", "white.measured"))
    missing = {k: v for k, v in body.items() if k != "dark_sem"}
    with pytest.raises(ConfigError, match=r"^white\.toml: white\.measured\.dark_sem"):
        WhiteLevel.from_table(Table(missing, "white.toml", "white.measured"))
    with pytest.raises(ConfigError, match=r"^white\.toml: white\.measured\.colour"):
        WhiteLevel.from_table(Table({**body, "colour": "red"}, "white.toml", "white.measured"))


def test_the_detector_is_its_driver_and_measuring_options_not_where_it_is_plugged_in():
    meter = DeviceConfig("keithley6485", {"port": "/dev/ttyUSB0", "nplc": 1.0, "range": "auto", "timeout_s": 2.0})
    moved = DeviceConfig("keithley6485", {"range": "auto", "nplc": 1.0, "port": "/dev/ttyUSB3", "baudrate": 57600})
    assert detector_identity(meter, False) == "keithley6485 nplc=1.0 range='auto'"
    assert detector_identity(moved, False) == detector_identity(meter, False)  # options sorted, connection left out
    assert detector_identity(DeviceConfig("keithley6485", {"nplc": 10.0}), False) != detector_identity(meter, False)
    assert detector_identity(meter, True) == "keithley6485 nplc=1.0 range='auto' (simulated)"  # its --simulate twin
    assert detector_identity(DeviceConfig("simulated", {}), True) == "simulated"  # already says so
    assert {"port", "device", "folder"} <= set(CONNECTION_OPTIONS)
