"""The runner: resume after SIGKILL and Ctrl-C, refusal of a changed campaign, faults."""

import csv
import signal
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from acquisition.campaign import load_campaign
from acquisition.cli import main
from acquisition.products.export import export_csv
from acquisition.run.journal import Journal
from acquisition.run.runner import RunInterrupted
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

from ..waiting import wait_until
from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG


@pytest.fixture
def campaign_file(tmp_path):
    p = tmp_path / "campaign.toml"
    p.write_text(CAMPAIGN)
    return p


def exported(folder, tmp_path, name):
    """The folder's export without its wall-clock column: the runs compared ran at other times."""
    out = tmp_path / f"{name}.csv"
    export_csv(folder, out)
    with out.open() as f:
        rows = list(csv.reader(f))
    wall = rows[0].index("time_utc")
    return [row[:wall] + row[wall + 1:] for row in rows]


def test_uninterrupted_run_measures_every_planned_configuration_once(campaign_file, tmp_path):
    c, rig = load_campaign(campaign_file), load_rig(SIM_RIG)
    result = run_campaign(c, rig, tmp_path / "a", simulate=True)
    assert result.samples_done == result.samples_planned > 0
    with Journal.open(tmp_path / "a") as j:
        rows = list(j.rows())
        samples = [r for r in rows if r.kind == "sample"]
        assert len({r.config_index for r in samples}) == len(samples) == result.samples_planned
        assert [r.seq for r in rows] == list(range(len(rows)))
        kinds = [r.kind for r in rows]
        assert kinds[0] == "dark" and kinds[1] == "white" and kinds[-1] == "white"
        assert sum(k == "dark" for k in kinds) == 1 + (result.samples_planned - 1) // 10
        darks = [r for r in rows if r.kind == "dark"]
        assert all(abs(v) < 1e-11 for r in darks for vals in r.readings for v in vals)  # light off
        assert all(len(r.readings[0]) == 2 for r in samples)  # repeats
        assert np.mean([r.readings[0][0] != r.readings[0][1] for r in samples]) > 0.5  # repeats are new noise
    # running again on the finished folder measures nothing more
    again = run_campaign(c, rig, tmp_path / "a", simulate=True)
    assert again.steps_taken == 0


def committed_rows(folder) -> int:
    """Rows the journal holds now, read without writing: it is SQLite in WAL mode, so a
    read-only reader sees every committed row and never gets in the writer's way."""
    path = Journal.path_in(folder)
    if not path.exists():
        return 0
    try:
        conn = sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True)
        try:
            return int(conn.execute("SELECT count(*) FROM samples").fetchone()[0])
        finally:
            conn.close()
    except sqlite3.OperationalError:  # being created (no table yet), or busy for a moment
        return 0


def test_sigkill_at_random_moments_then_resume_equals_an_uninterrupted_run(campaign_file, tmp_path):
    ref = tmp_path / "ref"
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(ref), "--simulate"]) == 0
    expected = exported(ref, tmp_path, "ref")
    with Journal.open(ref) as j:
        hardware_s = j.last().t_end_s
    out = tmp_path / "killed"
    rng = np.random.default_rng(5)
    # Each run is killed once the journal has grown by 1-4 rows: the kills land all through the
    # campaign (after samples and after references alike), whatever the machine's speed. The
    # virtual clock then sleeps the campaign's hardware time in about 2 s of real time, so rows
    # are tens of ms apart and a kill lands before the next row commits, in the step after it.
    cmd = [sys.executable, "-m", "acquisition.cli", "run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out),
           "--simulate", "--speed", f"{hardware_s / 2.0:.6g}"]
    kills = 0
    while True:  # each run makes progress (at least one row), so this ends with the campaign
        if Journal.path_in(out).exists():
            with Journal.open(out) as j:  # nobody else has it open now
                before = len(list(j.rows()))
        else:
            before = 0
        target = before + int(rng.integers(1, 5))
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            wait_until(lambda: proc.poll() is not None or committed_rows(out) >= target,
                       f"run {kills + 1} to commit row {target} or finish")
        finally:
            proc.kill()  # SIGKILL; nothing if it has finished by itself
            proc.wait()
        if proc.returncode != -signal.SIGKILL:
            assert proc.returncode == 0
            break
        kills += 1
    with Journal.open(out) as j:
        killed_in_a_run = sum(r["status"] == "running" for r in j.runs())  # never got to end_run
    assert kills >= killed_in_a_run >= 10  # a kill after the last row may land after end_run
    assert subprocess.run(cmd[:-2], capture_output=True).returncode == 0  # a finished folder: nothing to do
    got = exported(out, tmp_path, "killed")
    assert got == expected


def test_ctrl_c_stops_after_the_sample_parks_and_switches_off(campaign_file, tmp_path):
    from acquisition.planner import make_plan
    from acquisition.run.bench import open_bench
    from acquisition.run.folder import open_folder
    from acquisition.run.runner import Runner

    c, rig = load_campaign(campaign_file), load_rig(SIM_RIG)
    plan = make_plan(c, rig)
    journal, plan = open_folder(tmp_path / "f", c, rig, plan, simulate=True)

    def progress(done, total, eta):
        if done == 5:
            signal.raise_signal(signal.SIGINT)

    with journal, open_bench(rig, simulate=True) as bench:
        with pytest.raises(RunInterrupted, match="run again to resume"):
            Runner(plan, bench, journal, progress=progress).run()
        assert journal.count("sample") == 5
        assert bench.world.joints == {n: a.park_deg for n, a in rig.axes.items()}
        assert not bench.world.light_on
        assert journal.runs()[-1]["status"] == "interrupted"
    result = run_campaign(c, rig, tmp_path / "f", simulate=True)
    assert result.samples_done == result.samples_planned


def test_changed_campaign_in_an_old_folder_is_refused_unless_new_run(campaign_file, tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate"]) == 0
    campaign_file.write_text(CAMPAIGN.replace("repeats = 2", "repeats = 3"))
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate"]) == 2
    err = capsys.readouterr().err
    assert "different or changed campaign" in err and err.count("\n") == 1
    assert sorted(p.name for p in out.iterdir()) == before
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate", "--new-run"]) == 0
    assert any(p.name.startswith("previous-") for p in out.iterdir())


def test_status_and_export_of_a_folder(campaign_file, tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate"]) == 0
    assert main(["status", str(out)]) == 0
    text = capsys.readouterr().out
    assert "grey-test" in text and "complete" in text
    assert main(["export", str(out), "--csv", str(tmp_path / "x.csv")]) == 0
    with (tmp_path / "x.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ["seq", "kind", "time_utc"] and len(rows) > 10
    assert main(["status", str(tmp_path / "nothing")]) == 2
    assert main(["status"]) == 2


def test_photocell_campaign_needs_no_camera_or_exr_libraries(campaign_file, tmp_path):
    code = (
        "import sys\n"
        "from acquisition.cli import main\n"
        f"rc = main(['run', {str(campaign_file)!r}, '--rig', {str(SIM_RIG)!r}, '--out', {str(tmp_path / 'f')!r}, '--simulate'])\n"
        "assert rc == 0, rc\n"
        "print('loaded:' + ','.join(m for m in ('cv2', 'rawpy', 'OpenEXR', 'tifffile') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip().splitlines()
    assert out[-1] == "loaded:"


def test_a_dark_corrected_detector_takes_no_darks(campaign_file, tmp_path):
    import tomllib

    from drivers.rig import parse_rig

    rig = parse_rig(tomllib.loads(SIM_RIG.read_text().replace('[detector]\ndriver = "simulated"',
                                                              '[detector]\ndriver = "simulated"\ndark_corrected = true')), "rig.toml")
    c = load_campaign(campaign_file)
    from acquisition.planner import make_plan

    assert make_plan(c, rig).estimate["darks"] == 0 and make_plan(c, load_rig(SIM_RIG)).estimate["darks"] > 0
    run_campaign(c, rig, tmp_path / "f", simulate=True)
    with Journal.open(tmp_path / "f") as j:
        assert j.count("dark") == 0 and j.count("white") > 0


def test_calibration_ids_in_force_are_journalled_with_every_sample(campaign_file, tmp_path, capsys):
    from calibration.files import write_calibration

    cal = write_calibration("white", {"name": "Spectralon", "reflectance": 0.99}, tmp_path / "calibrations")
    out = tmp_path / "f"
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate",
                 "--calibration", str(cal.path)]) == 0
    with Journal.open(out) as j:
        assert all(r.calibration_ids == [cal.id] for r in j.rows())
    tampered = tmp_path / "bad.toml"
    tampered.write_text(cal.path.read_text().replace("0.99", "0.98"))
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(tmp_path / "g"), "--simulate",
                 "--calibration", str(tampered)]) == 2
    assert "bad.toml" in capsys.readouterr().err


def test_resume_refuses_another_rig_or_mode_and_new_run_moves_it_aside(campaign_file, tmp_path, capsys):
    import tomllib

    from drivers.rig import parse_rig

    out = tmp_path / "f"
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate"]) == 0
    other = tmp_path / "other.toml"
    other.write_text(SIM_RIG.read_text().replace("max_deg = 85.0", "max_deg = 84.0", 1))
    capsys.readouterr()
    assert main(["run", str(campaign_file), "--rig", str(other), "--out", str(out), "--simulate"]) == 2
    assert "different or changed rig" in capsys.readouterr().err
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out)]) == 0  # the real bench now:
    assert (out / "dry-run" / "journal.sqlite").exists()  # the dry run moved aside, the real one started afresh
    assert main(["run", str(campaign_file), "--rig", str(SIM_RIG), "--out", str(out), "--simulate"]) == 2
    assert "holds a real run" in capsys.readouterr().err  # a dry run never lands on real rows
    assert main(["run", str(campaign_file), "--rig", str(other), "--out", str(out), "--simulate", "--new-run"]) == 0
    assert sum(p.name.startswith("previous-") for p in out.iterdir()) == 1
    # ports do not count: an emulated bench gets new ptys every time
    from acquisition.run.folder import rig_fingerprint

    emulated = parse_rig(tomllib.loads(SIM_RIG.read_text().replace('[bus.main]\ndriver = "simulated"',
                                                                   '[bus.main]\nport = "/dev/pts/3"')), "x")
    assert rig_fingerprint(emulated) == rig_fingerprint(emulated.with_ports({"bus.main": "/dev/pts/9"}))


def test_a_bad_sample_table_is_refused_before_anything_is_written(campaign_file, tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text(SIM_RIG.read_text() + '\n[sample]\nmodel = "Lambert"\nalbedo = -0.25\n')
    out = tmp_path / "run"
    assert main(["run", str(campaign_file), "--rig", str(rig), "--out", str(out), "--simulate"]) == 2
    err = capsys.readouterr().err
    assert "sample" in err and "albedo" in err and "-0.25" in err and "np.float64" not in err and err.count("\n") == 1
    assert not out.exists()
