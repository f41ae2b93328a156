"""acquisition.cli.emulate: ``gonio emulate`` writes a rig on ptys that the other commands use,
stops cleanly on SIGTERM, puts the asked reply faults on the Dynamixel buses, leaves the meter
dark with ``--no-physics``, and gives back the SIGTERM handler it took."""

from __future__ import annotations

import re
import signal
import subprocess
import sys

from acquisition.cli import main

from ..drivers.rig_examples import GEOMETRY, RIG
from ..waiting import HANG_S, wait_until


def test_gonio_emulate_writes_a_rig_that_every_command_can_use(tmp_path, capsys):
    import subprocess
    import sys

    source = tmp_path / "bench.toml"
    source.write_text(RIG + GEOMETRY)
    out = tmp_path / "virtual.toml"
    proc = subprocess.Popen([sys.executable, "-m", "acquisition.cli", "emulate", "--rig", str(source), "--write-rig", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # the rig is written atomically once the emulators run (or emulate exits with an error)
        wait_until(lambda: out.exists() or proc.poll() is not None, "gonio emulate to write the rig or exit")
        assert out.exists(), proc.stderr.read() if proc.poll() is not None else "emulate wrote no rig"
        assert "/dev/pts/" in out.read_text()
        assert main(["status", "--rig", str(out)]) == 0
        assert "MODEL 6485" in capsys.readouterr().out
        assert main(["read", "--rig", str(out), "--n", "2"]) == 0
    finally:
        proc.terminate()  # SIGTERM: the emulators stop cleanly
        stdout, _ = proc.communicate(timeout=HANG_S)
    assert proc.returncode == 0 and "emulators stopped" in stdout


def test_gonio_emulate_faults_make_the_buses_noisy_from_the_first_reply_and_bad_ones_are_one_line(tmp_path, capsys):
    source = tmp_path / "bench.toml"
    source.write_text(RIG + GEOMETRY)
    out = tmp_path / "virtual.toml"
    assert main(["emulate", "--rig", str(source), "--write-rig", str(out), "--faults", "corrupt=0.2,drop=1.5"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--faults 'corrupt=0.2,drop=1.5': drop must be a probability" in err
    assert not out.exists()  # nothing started, nothing written
    assert main(["emulate", "--rig", str(source), "--write-rig", str(out), "--faults", "corrupt=0.2,drop=0.1,seed=3",
                 "--duration-s", "0.01"]) == 0
    assert "reply faults on the Dynamixel buses from the first reply: corrupt=0.2,drop=0.1,seed=3" in capsys.readouterr().out


def emulating(tmp_path, *flags: str):
    """``gonio emulate`` of the example bench as a process of its own, once its rig is written."""
    source = tmp_path / "bench.toml"
    source.write_text(RIG + GEOMETRY)
    out = tmp_path / "virtual.toml"
    proc = subprocess.Popen([sys.executable, "-m", "acquisition.cli", "emulate", "--rig", str(source), "--write-rig",
                             str(out), *flags], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: out.exists() or proc.poll() is not None, "gonio emulate to write the rig or exit")
    assert out.exists(), proc.communicate(timeout=HANG_S)[1]
    return proc, out


def stop(proc: subprocess.Popen) -> str:
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=HANG_S)
    assert proc.returncode == 0 and "Traceback" not in stderr, stderr
    return stdout


def test_without_physics_the_meter_reads_nothing_and_with_it_the_lit_sample(tmp_path, capsys):
    means = {}
    for flags in ((), ("--no-physics",)):
        where = tmp_path / ("-".join(flags) or "physics")
        where.mkdir()
        proc, out = emulating(where, *flags)
        try:
            assert main(["read", "--rig", str(out), "--n", "3"]) == 0
            printed = capsys.readouterr().out
        finally:
            stop(proc)
        means[flags] = float(re.search(r"^mean (\S+) A,", printed, flags=re.M).group(1))
    assert means[("--no-physics",)] == 0.0 and means[()] > 0.0


def test_the_ports_are_listed_and_the_sigterm_handler_given_back(tmp_path, capsys):
    source = tmp_path / "bench.toml"
    source.write_text(RIG + GEOMETRY)
    out = tmp_path / "virtual.toml"
    before = signal.getsignal(signal.SIGTERM)
    assert main(["emulate", "--rig", str(source), "--write-rig", str(out), "--duration-s", "0.01"]) == 0
    assert signal.getsignal(signal.SIGTERM) is before
    lines = capsys.readouterr().out.splitlines()
    ports = dict(line.split() for line in lines[:3])
    assert set(ports) == {"bus.main", "detector", "light"} and all(p.startswith("/dev/pts/") for p in ports.values())
    assert lines[3] == f"wrote {out}; try: gonio status --rig {out}   (Ctrl-C to stop)"
    assert lines[-1] == "emulators stopped" and "reply faults" not in "\n".join(lines)
    written = out.read_text()
    assert all(f'"{p}"' in written for p in ports.values())  # the copy of the rig points at them
