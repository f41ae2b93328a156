"""The manual commands through the real drivers against `gonio emulate`'s virtual bench."""

import tomllib

import pytest

from acquisition.cli import main
from drivers.rig import dump_rig, parse_rig
from simulator.emulators.bench import EmulatedBench

from ..drivers.rig_examples import GEOMETRY, RIG
from ..waiting import REPLY_S


@pytest.fixture
def bench(tmp_path):
    rig = parse_rig(tomllib.loads(RIG + GEOMETRY), "rig.toml")
    with EmulatedBench(rig) as b:  # real time: the CLI drives real serial ports
        path = tmp_path / "emulated.toml"
        path.write_text(dump_rig(b.rig))
        yield b, path


def test_status_move_read_park(bench, capsys):
    emu, rig = bench
    assert main(["status", "--rig", str(rig)]) == 0
    out = capsys.readouterr().out
    assert out.count("XM430-W350") == 2 and out.count("XL430-W250") == 2 and "MODEL 6485" in out
    assert main(["move", "--rig", str(rig), "light_zenith=12.5", "detector_zenith=3"]) == 0
    out = capsys.readouterr().out
    assert "light_zenith" in out and "NOT ARRIVED" not in out
    # light_zenith parks on close (on_close = "park"); detector_zenith stays where it went
    assert abs(emu.joints_deg()["detector_zenith"] - 3.0) < 0.2
    assert main(["read", "--rig", str(rig), "--n", "3"]) == 0
    assert "(n = 3)" in capsys.readouterr().out
    assert emu.light.state == "CLOSED"  # read opened the shutter, close closed it again
    assert main(["park", "--rig", str(rig)]) == 0
    assert abs(emu.joints_deg()["detector_zenith"] - 0.0) < 0.2


def test_wrong_model_is_a_one_line_error(bench, tmp_path, capsys):
    emu, rig = bench
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(rig.read_text().replace('model = "XL430-W250"', 'model = "XM430-W350"', 1))
    before = emu.buses["main"].stats()["packets_in"]
    assert main(["move", "--rig", str(wrong), "light_zenith=12"]) == 1  # the bench is not what the rig says
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "XL430-W250" in err and "Traceback" not in err
    assert emu.buses["main"].stats()["packets_in"] > before  # it did ask the servos


def test_servo_that_does_not_answer(bench, tmp_path, capsys):
    emu, rig = bench
    gone = tmp_path / "gone.toml"
    gone.write_text(rig.read_text().replace("id = 4", "id = 9", 1))
    assert main(["move", "--rig", str(gone), "light_zenith=12"]) == 1  # a device failure
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "id 9" in err
    assert main(["status", "--rig", str(gone)]) == 1
    assert "NO REPLY" in capsys.readouterr().out


def test_the_emulated_bench_puts_the_faults_on_every_bus_from_its_first_reply():
    import serial

    from simulator.emulators import dynamixel_protocol as p
    from simulator.emulators.reply_faults import ReplyFaults

    rig = parse_rig(tomllib.loads(RIG + GEOMETRY), "rig.toml")
    servo = rig.axes["light_zenith"]
    with EmulatedBench(rig, physics=False, bus_faults=ReplyFaults(corrupt=1.0)) as b, \
            serial.Serial(b.rig.buses[servo.bus].port, rig.buses[servo.bus].baudrate, timeout=REPLY_S) as line:
        line.write(p.build_packet(servo.id, p.PING))
        reply = line.read(14)  # the very first reply the bus makes
        assert len(reply) == 14 and p.crc16(reply[:-2]) != int.from_bytes(reply[-2:], "little")
        assert b.buses[servo.bus].replies_corrupted == 1
