"""``gonio process`` never leaves products half-written: killed at any point, the products
folder holds the previous run's products, byte for byte, and the next run tidies up.

The kills are real SIGKILLs of a real ``gonio process`` subprocess, at points chosen by
events, not by time: the subprocess runs the ``gonio`` command (``python -m acquisition.cli``)
under an audit hook (:func:`sys.addaudithook`, watching the file operations the command
makes anyway) that stops it with SIGSTOP just before a chosen operation — the first file
opened in the staging folder, the rename that completes a given product there, the exchange,
the fallback's second rename, the removal of the old products. The test waits for the stop
(``waitpid(WUNTRACED)``, an event), looks, and kills. Every point is an operation every run
makes, so none can be missed however fast or slow the machine; a run that ends without
reaching its point fails the test, naming it.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from acquisition.cli import main
from acquisition.products.process import ProcessSettings, process_folder
from acquisition.products.staging import (
    check_replaceable,
    leftovers,
    lock_file,
)
from drivers.ownership import Busy

from ..folders import copy_of, simulated_demo_folder
from ..waiting import wait_until

#: The settings of products A and products B (``gonio process`` flags).
A, B = ["--terms", "4"], ["--terms", "2"]

#: Runs ``python -m acquisition.cli ARGS...`` stopping itself (SIGSTOP) just before the
#: operation POINT names; ``fallback`` as MODE forces the two-rename swap.
STOPPING_GONIO = r"""
import os, runpy, signal, sys

point, arg, mode, *args = sys.argv[1:]
if mode == "fallback":
    import acquisition.products.staging as staging
    staging._renameat2 = lambda: None
STAGING = ".products-staging-"
state = {"renames": 0, "swapped": False}

def stop():
    os.kill(os.getpid(), signal.SIGSTOP)

def hook(event, hook_args):
    if event == "open" and point == "first-open" and STAGING in os.fsdecode(hook_args[0]):
        stop()
    elif event == "os.rename":
        src, dst = os.fsdecode(hook_args[0]), os.fsdecode(hook_args[1])
        if STAGING in os.path.dirname(dst) and point == "rename-to" and os.path.basename(dst) == arg:
            stop()  # the product named arg is complete in its temporary file, not yet in place
        elif STAGING in src and os.path.basename(dst) == "products":  # the fallback's second rename
            state["swapped"] = True
            if point == "between-renames":
                stop()
    elif event == "ctypes.dlsym" and hook_args[1] == "renameat2":  # looked up just before the exchange
        state["swapped"] = True
        if point == "exchange":
            stop()
    elif event == "shutil.rmtree" and point == "removing-old" and state["swapped"]:
        stop()

sys.addaudithook(hook)
sys.argv = ["gonio", *args]
runpy.run_module("acquisition.cli", run_name="__main__", alter_sys=True)
"""


def gonio(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "acquisition.cli", *args], capture_output=True, text=True)


class Stopped:
    """A ``gonio process`` subprocess stopped at its point (SIGSTOP), until :meth:`kill`."""

    def __init__(self, tmp: Path, folder: Path, point: str, arg: str, settings: list[str], mode: str):
        args = ["process", str(folder), *settings]
        self.products = folder / "products"
        self.what = f"gonio {' '.join(args)} stopping at {point} {arg}".strip()
        self.log = tmp / f"stopped-{point}-{arg}.log"
        with open(self.log, "w") as log:  # a file, not a pipe: a full pipe would stop it short of its point
            self.proc = subprocess.Popen([sys.executable, "-c", STOPPING_GONIO, point, arg or "-", mode, *args],
                                         stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        wait_until(self._stopped, f"{self.what} to reach its point")

    def _stopped(self) -> bool:
        pid, status = os.waitpid(self.proc.pid, os.WUNTRACED | os.WNOHANG)
        if pid == 0:
            return False
        if os.WIFSTOPPED(status):
            return True
        self.proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here: Popen must not wait again
        raise AssertionError(f"{self.what} ended ({self.proc.returncode}) before its point:\n{self.log.read_text()}")

    def kill(self) -> None:
        if self.proc.returncode is None:
            os.killpg(self.proc.pid, signal.SIGKILL)  # its own session: it and anything it started
            assert self.proc.wait() == -signal.SIGKILL

    def interrupt(self) -> int:
        """Ctrl-C: SIGINT, then let it go on; its exit code."""
        os.kill(self.proc.pid, signal.SIGINT)  # pending while it is stopped
        os.kill(self.proc.pid, signal.SIGCONT)
        return self.proc.wait()

    def staging(self) -> Path:
        """Its staging folder (the one named after its PID)."""
        (path,) = [p for p in leftovers(self.products) if f"-{self.proc.pid}-" in p.name]
        return path


def stop_at(tmp: Path, folder: Path, point: str, arg: str = "", settings=B, mode: str = "exchange") -> Stopped:
    return Stopped(tmp, folder, point, arg, settings, mode)


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with its content's hash."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def make(folder: Path, **files: str) -> Path:
    folder.mkdir()
    for name, text in files.items():
        (folder / name).write_text(text)
    return folder


def assert_complete(products: Path) -> dict:
    """``products`` holds exactly what its manifest lists (and the manifest), each readable;
    returns the manifest."""
    from processing.textures import read_textures

    manifest = json.loads((products / "manifest.json").read_text())
    assert set(snapshot(products)) == {*manifest["files"], "manifest.json"}
    for name in manifest["files"]:
        if name.endswith(".npz"):
            with np.load(products / name) as npz:
                assert npz["values"].shape == (manifest["summary"]["resolution"] ** 2,) * 2
    assert read_textures(products / "textures.exr")
    json.loads((products / "fits.json").read_text())
    assert "staging" not in (products / "report.md").read_text()  # figures linked relative to the report
    return manifest


@pytest.fixture
def folder(tmp_path_factory, tmp_path):
    return copy_of(simulated_demo_folder(tmp_path_factory), tmp_path / "run")


def test_a_kill_at_any_point_leaves_the_previous_products_and_the_next_run_tidies_up(folder, tmp_path):
    products = folder / "products"
    assert main(["process", str(folder), *A]) == 0
    a = assert_complete(products)
    products_a = snapshot(products)

    # killed while building B: products A stay, byte for byte. The points, and the products
    # complete in the staging folder there: none (it is empty); one; two; all but report.md;
    # all but the manifest; all, just before the exchange.
    named = set(a["files"])  # B's are named as A's
    points = [("first-open", "", set()), ("rename-to", "matrix-half-diff.npz", {"matrix.npz"}),
              ("rename-to", "textures.exr", {"matrix.npz", "matrix-half-diff.npz"}),
              ("rename-to", "report.md", named - {"report.md"}), ("rename-to", "manifest.json", named),
              ("exchange", "", named | {"manifest.json"})]
    killed = None
    for point, arg, staged in points:
        run = stop_at(tmp_path, folder, point, arg)
        try:
            assert {n for n in snapshot(run.staging()) if not Path(n).name.startswith(".")} == staged, (point, arg)
            if killed is not None:  # this run began by removing what the killed one left
                assert leftovers(products) == [run.staging()] and not killed.exists()
            if point == "first-open":
                with pytest.raises(Busy, match="in use by PID"):  # one update at a time
                    process_folder(folder, ProcessSettings(terms=2))
            if point == "exchange":
                assert_complete(run.staging())
            killed = run.staging()
        finally:
            run.kill()
        assert snapshot(products) == products_a, (point, arg)
        assert_complete(products)

    # the next full run succeeds, builds products B and leaves nothing else behind
    done = gonio("process", str(folder), *B)
    assert done.returncode == 0, done.stderr
    b = assert_complete(products)
    assert b["key"] != a["key"] and b["summary"]["factorization"]["terms"] == 2
    assert leftovers(products) == [] and not lock_file(products).exists()
    assert f"removing {killed.name}, left by a killed run" in done.stderr

    # killed after the exchange, while deleting the old products: the new ones (A again) are in place
    run = stop_at(tmp_path, folder, "removing-old", settings=A)
    old = run.staging()
    run.kill()
    assert assert_complete(products)["key"] == a["key"]
    assert json.loads((old / "manifest.json").read_text())["key"] == b["key"]  # B, on its way out
    products_a = snapshot(products)
    inode = products.stat().st_ino
    assert gonio("process", str(folder), *A).returncode == 0  # up to date: only the leftovers removed
    assert snapshot(products) == products_a and products.stat().st_ino == inode and leftovers(products) == []

    # the fallback (no renameat2) killed between its two renames: no products/, the old ones
    # beside it; the next run puts them back (A is up to date again: nothing recomputed)
    run = stop_at(tmp_path, folder, "between-renames", settings=B, mode="fallback")
    run.kill()
    assert not products.exists()
    (old,) = [p for p in leftovers(products) if p.name.startswith(".products-old-")]
    assert snapshot(old) == products_a
    done = gonio("-v", "process", str(folder), *A)
    assert done.returncode == 0, done.stderr
    assert "put back the previous products" in done.stderr and "nothing to do" in done.stderr
    assert snapshot(products) == products_a and leftovers(products) == []


def test_the_up_to_date_path_touches_nothing(folder):
    assert main(["process", str(folder), *A]) == 0
    products = folder / "products"
    before = snapshot(products), products.stat().st_ino, products.stat().st_mtime_ns, folder.stat().st_mtime_ns
    assert main(["process", str(folder), *A]) == 0
    # not even a lock file made and removed again: the folders' mtimes would show it
    assert (snapshot(products), products.stat().st_ino, products.stat().st_mtime_ns, folder.stat().st_mtime_ns) == before


def test_a_run_that_fails_removes_its_staging_and_leaves_the_products(folder, tmp_path):
    assert main(["process", str(folder), *A]) == 0
    products = folder / "products"
    before = snapshot(products)
    # bad input found late: the MERL table's shape, after the matrices and textures were staged
    with pytest.raises(ValueError, match="IsotropicTable: shape"):
        process_folder(folder, ProcessSettings(terms=2, merl_shape=(0, 1, 1)))
    assert snapshot(products) == before and leftovers(products) == [] and not lock_file(products).exists()
    # Ctrl-C with the matrices staged: exit 130, the same
    run = stop_at(tmp_path, folder, "rename-to", "textures.exr")
    staging = run.staging()
    assert (staging / "matrix.npz").exists()
    assert run.interrupt() == 130
    assert "gonio: interrupted" in run.log.read_text()
    assert snapshot(products) == before and not staging.exists() and not lock_file(products).exists()


def test_an_out_folder_with_other_content_is_refused(folder, tmp_path, capsys):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "thesis.tex").write_text("years of work")
    assert main(["process", str(folder), "--out", str(theirs)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--out {theirs}" in err[0] and "manifest.json" in err[0]
    assert snapshot(theirs) == {"thesis.tex": hashlib.sha256(b"years of work").hexdigest()}
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
    # an empty one is fine; one with a manifest.json holds products: replaced whole, whatever else is in it
    empty = tmp_path / "empty"
    empty.mkdir()
    check_replaceable(empty, "--out")
    earlier = make(tmp_path / "earlier", **{"manifest.json": "{}", "notes.txt": "kept in products/ by hand"})
    assert main(["process", str(folder), "--out", str(earlier), *A]) == 0
    assert_complete(earlier)  # exactly the products: notes.txt went with the old folder
