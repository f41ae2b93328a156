"""Manual control commands on a simulated rig, and their bad-input paths."""

from pathlib import Path

import pytest

from acquisition.cli import main

SIM_RIG = Path(__file__).parent.parent / "data" / "sim_rig.toml"


def one_line_error(capsys, expect):
    out = capsys.readouterr()
    assert out.err.count("\n") == 1, out.err
    assert "Traceback" not in out.err and expect in out.err, out.err


def test_move_read_park_status_on_a_simulated_rig(capsys):
    assert main(["move", "--rig", str(SIM_RIG), "light_zenith=30", "detector_azimuth=120.5", "detector_zenith=40"]) == 0
    out = capsys.readouterr().out
    assert "light_zenith" in out and "120.500" in out and "NOT ARRIVED" not in out
    assert main(["read", "--rig", str(SIM_RIG), "--n", "4"]) == 0
    out = capsys.readouterr().out
    assert "mean" in out and "standard deviation" in out and "(n = 4)" in out
    assert main(["park", "--rig", str(SIM_RIG)]) == 0
    assert main(["status", "--rig", str(SIM_RIG)]) == 0
    assert "simulated photocell" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv,expect",
    [
        (["move", "--rig", str(SIM_RIG), "elbow=3"], "no axis 'elbow'"),
        (["move", "--rig", str(SIM_RIG), "light_zenith=95"], "outside the limits [-85, 85] deg"),
        (["move", "--rig", str(SIM_RIG), "light_zenith"], "expected AXIS=DEG"),
        (["move", "--rig", str(SIM_RIG), "light_zenith=abc"], "is not a number of degrees"),
        (["move", "--rig", str(SIM_RIG), "light_zenith=nan"], "not a finite angle"),
        (["read", "--rig", str(SIM_RIG), "--n", "0"], "--n: expected an integer >= 1, got 0"),
        (["status", "--rig", "/no/such/rig.toml"], "/no/such/rig.toml: file not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, expect):
    assert main(argv) == 2
    one_line_error(capsys, expect)


def test_malformed_rig_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(SIM_RIG.read_text().replace("max_deg = 85.0", "max_deg = 'high'", 1))
    assert main(["status", "--rig", str(bad)]) == 2
    one_line_error(capsys, "axes.light_zenith.max_deg")


def test_missing_port_is_a_clear_error_and_a_device_failure(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text(SIM_RIG.read_text().replace('[detector]\ndriver = "simulated"',
                                               '[detector]\ndriver = "keithley6485"\nport = "/dev/ttyNOPE9"'))
    assert main(["read", "--rig", str(rig)]) == 1  # the README: device failures exit 1
    one_line_error(capsys, "/dev/ttyNOPE9")


def test_ports_lists_devices_with_their_latency_or_says_none(capsys):
    assert main(["ports"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines and (lines[0].startswith("no serial ports") or all(
        line.startswith("/dev/") and " latency " in line for line in lines if not line.startswith("advice:")))
    from acquisition.cli.manual import latency_timer_ms

    assert latency_timer_ms("/dev/ttyNOPE99") is None
