"""An archived, shared or read-only campaign folder is read and reprocessed as it is: the
commands that only read open the journal read-only (nothing written into the folder, not even
SQLite's -wal/-shm), and the products go to ``--out``."""

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from acquisition.campaign import load_campaign
from acquisition.cli import main
from acquisition.run.journal import Journal
from acquisition.run.staged import run_campaign
from drivers.rig import load_rig

from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished simulated campaign folder (photocell, darks and whites)."""
    base = tmp_path_factory.mktemp("read-only")
    (base / "c.toml").write_text(CAMPAIGN)
    run_campaign(load_campaign(base / "c.toml"), load_rig(SIM_RIG), base / "f", simulate=True)
    return base / "f"


def fingerprint(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (and every directory) with its content's hash."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def test_the_reading_commands_write_nothing_into_the_folder(finished, tmp_path, capsys):
    folder = tmp_path / "f"
    shutil.copytree(finished, folder)
    before = fingerprint(folder)
    assert not any(name.endswith(("-wal", "-shm")) for name in before)
    assert main(["status", str(folder)]) == 0
    assert main(["export", str(folder), "--csv", str(tmp_path / "f.csv")]) == 0
    assert main(["process", str(folder), "--terms", "1", "--out", str(tmp_path / "products")]) == 0
    assert main(["report", str(folder), "--out", str(tmp_path / "products")]) == 0
    with Journal.open(folder, read_only=True) as j:
        assert j.count("sample") > 0
    assert fingerprint(folder) == before  # no file changed, none appeared (no -wal, no -shm, no products/)
    assert (tmp_path / "products" / "matrix.npz").is_file() and (tmp_path / "products" / "report.md").is_file()
    assert "samples -> " + str(tmp_path / "products") in capsys.readouterr().out


def test_a_report_elsewhere_reads_the_folders_own_products(finished, tmp_path, capsys):
    folder = tmp_path / "f"
    shutil.copytree(finished, folder)
    assert main(["process", str(folder), "--terms", "1"]) == 0  # DIR/products, as usual
    before = fingerprint(folder)
    out = tmp_path / "report"
    assert main(["report", str(folder), "--out", str(out)]) == 0  # OUT holds no products: DIR's are reported
    assert (out / "report.md").is_file() and not (out / "matrix.npz").exists()
    assert f"wrote {out / 'report.md'}" in capsys.readouterr().out
    assert fingerprint(folder) == before


def test_a_journal_left_with_its_wal_is_read_whole_read_only(finished, tmp_path):
    """A run killed before SQLite checkpointed leaves rows only in the -wal: a read-only reader
    needs them (through the -shm, or, without one, from a private copy)."""
    folder = tmp_path / "f"
    shutil.copytree(finished, folder)
    script = ("import os, sys\nfrom pathlib import Path\nfrom acquisition.run.journal import Journal\n"
              "j = Journal.open(Path(sys.argv[1]))\nj.set_meta('left_in_the_wal', 'yes')\nos._exit(0)  # killed: no checkpoint\n")
    subprocess.run([sys.executable, "-c", script, str(folder)], check=True)
    wal, shm = Path(f"{Journal.path_in(folder)}-wal"), Path(f"{Journal.path_in(folder)}-shm")
    assert wal.stat().st_size > 0 and shm.exists()
    with Journal.open(folder, read_only=True) as j:
        assert j.meta()["left_in_the_wal"] == "yes"
    shm.unlink()  # a -shm a reader would have to create: it reads a copy instead
    before = fingerprint(folder)
    with Journal.open(folder, read_only=True) as j:
        assert j.meta()["left_in_the_wal"] == "yes" and j.count("sample") > 0
    assert fingerprint(folder) == before and not shm.exists()


def _read_only_runner(folder: Path):
    """A way to run the CLI on ``folder`` made really read-only, or a reason why not.

    Not root: the permissions (chmod a-w) stop writes. Root ignores them, so the folder is
    bind-mounted read-only in a mount namespace of its own (unshare -m) around the command."""
    if os.geteuid() != 0:
        for p in [folder, *folder.rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)

        def run(args):
            return main(args)

        return run, None
    unshare = shutil.which("unshare")
    if unshare is None:
        return None, "running as root (chmod does not stop root) and unshare(1) is not installed"
    mount = (f'mount --bind "{folder}" "{folder}" && mount -o remount,bind,ro "{folder}" || exit 99; '
             f'touch "{folder}/probe" 2>/dev/null && exit 98; exec "$@"')

    def run(args):
        got = subprocess.run([unshare, "-m", "--propagation", "private", "sh", "-c", mount, "sh", sys.executable, "-m",
                              "acquisition.cli", *args], capture_output=True, text=True)
        assert got.returncode != 98, "the bind mount did not make the folder read-only"
        sys.stdout.write(got.stdout)
        sys.stderr.write(got.stderr)
        return got.returncode

    probe = subprocess.run([unshare, "-m", "--propagation", "private", "sh", "-c", mount, "sh", "true"],
                           capture_output=True, text=True)
    if probe.returncode == 99:
        return None, f"running as root (chmod does not stop root) and a read-only bind mount is refused: {probe.stderr.strip()}"
    return run, None


def _restore_permissions(folder: Path) -> None:
    for p in [folder, *folder.rglob("*")]:
        p.chmod(p.stat().st_mode | 0o200)


def test_a_really_read_only_folder_is_read_and_reprocessed_elsewhere(finished, tmp_path, capsys):
    folder = tmp_path / "archive" / "f"
    shutil.copytree(finished, folder)
    before = fingerprint(folder)
    run, why = _read_only_runner(folder)
    if run is None:
        pytest.skip(why)
    try:
        assert run(["status", str(folder)]) == 0
        assert "32/32 samples" in capsys.readouterr().out
        assert run(["export", str(folder), "--csv", str(tmp_path / "f.csv")]) == 0
        assert (tmp_path / "f.csv").is_file()
        capsys.readouterr()
        assert run(["process", str(folder), "--terms", "1"]) == 2  # where would the products go?
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{folder}: the folder is read-only" in err and "--out" in err
        assert run(["report", str(folder)]) == 2
        assert "read-only" in capsys.readouterr().err
        out = tmp_path / "products"
        assert run(["process", str(folder), "--terms", "1", "--out", str(out)]) == 0
        assert run(["report", str(folder), "--out", str(out)]) == 0
        assert (out / "matrix.npz").is_file() and (out / "report.md").is_file()
    finally:
        _restore_permissions(folder)
    assert fingerprint(folder) == before


@pytest.mark.parametrize("left_wal", [False, True], ids=["checkpointed", "a -wal left without its -shm"])
def test_the_monitor_reads_a_really_read_only_folder_and_writes_nothing_into_it(finished, tmp_path, left_wal):
    folder = tmp_path / "archive" / "f"
    shutil.copytree(finished, folder)
    if left_wal:  # a run killed before SQLite checkpointed, the folder archived without the -shm
        script = ("import os, sys\nfrom pathlib import Path\nfrom acquisition.run.journal import Journal\n"
                  "j = Journal.open(Path(sys.argv[1]))\nj.set_meta('campaign_name', 'only-in-the-wal')\nos._exit(0)\n")
        subprocess.run([sys.executable, "-c", script, str(folder)], check=True)
        Path(f"{Journal.path_in(folder)}-shm").unlink()
    before = fingerprint(folder)
    probe = ("import json, sys; from acquisition.monitor.state import Monitor; "
             "s = json.loads(Monitor(sys.argv[1], refresh_s=0, heavy_s=0, heavy_share=0).state_json()); "
             "print(s['done'], s['running'], s['campaign'])")
    if os.geteuid() != 0:
        for p in [folder, *folder.rglob("*")]:
            p.chmod(p.stat().st_mode & ~0o222)
        command = [sys.executable, "-c", probe, str(folder)]
    else:
        unshare = shutil.which("unshare")
        if unshare is None:
            pytest.skip("running as root (chmod does not stop root) and unshare(1) is not installed")
        mount = (f'mount --bind "{folder}" "{folder}" && mount -o remount,bind,ro "{folder}" || exit 99; '
                 f'touch "{folder}/probe" 2>/dev/null && exit 98; exec "$@"')
        command = [unshare, "-m", "--propagation", "private", "sh", "-c", mount, "sh", sys.executable, "-c", probe,
                   str(folder)]
    try:
        got = subprocess.run(command, capture_output=True, text=True)
    finally:
        _restore_permissions(folder)
    if got.returncode == 99:
        pytest.skip(f"a read-only bind mount is refused: {got.stderr.strip()}")
    assert got.returncode == 0, got.stderr
    done, running, name = got.stdout.split()
    assert (done, running) == ("32", "False") and (name == "only-in-the-wal") == left_wal
    assert fingerprint(folder) == before
