"""acquisition.products.staging on plain folders: the swap exchanges the products in one step
(or falls back to two renames), a new destination is a plain rename, a failed block leaves the
destination as it was, and the recovery after a kill between the renames (test_process_atomic.py
kills a real ``gonio process`` at each of these points)."""

from __future__ import annotations

import ctypes
import errno
import hashlib
import logging
import os
from pathlib import Path

import pytest

from acquisition.products import staging as products_staging
from acquisition.products.staging import (
    check_replaceable,
    holding_products,
    leftovers,
    lock_file,
    products_folder,
    recover,
    staged_products,
    swap_into_place,
)
from drivers.ownership import Busy

from ..holders import holding
from .test_process_atomic import make, snapshot


def test_the_swap_exchanges_the_folders_in_one_step(tmp_path, monkeypatch):
    if products_staging._renameat2() is None:
        pytest.skip("no renameat2 here (not Linux glibc >= 2.28)")
    dest = make(tmp_path / "products", **{"manifest.json": "old", "stale.txt": "old"})
    stage = make(tmp_path / ".products-staging-1-x", **{"manifest.json": "new"})

    def no_rename(*args):
        raise AssertionError("renamed instead of exchanged")

    monkeypatch.setattr(products_staging.os, "rename", no_rename)
    swap_into_place(stage, dest)
    monkeypatch.undo()
    assert snapshot(dest) == {"manifest.json": hashlib.sha256(b"new").hexdigest()}  # stale.txt went with the old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["products"]


@pytest.mark.parametrize("why", ["no renameat2", "EINVAL"])
def test_the_swap_falls_back_to_two_renames(tmp_path, monkeypatch, why):
    def refusing():
        def fn(*args):
            ctypes.set_errno(errno.EINVAL)  # what a filesystem without RENAME_EXCHANGE answers
            return -1
        return fn

    monkeypatch.setattr(products_staging, "_renameat2", (lambda: None) if why == "no renameat2" else refusing)
    renames = []
    rename = os.rename
    monkeypatch.setattr(products_staging.os, "rename", lambda a, b: (renames.append((Path(a).name, Path(b).name)),
                                                                     rename(a, b)))
    dest = make(tmp_path / "products", **{"manifest.json": "old"})
    stage = make(tmp_path / ".products-staging-1-x", **{"manifest.json": "new"})
    swap_into_place(stage, dest)
    assert [b for _, b in renames][1:] == ["products"] and renames[0][1].startswith(".products-old-")
    assert (dest / "manifest.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["products"]


def test_a_new_destination_is_a_plain_rename(tmp_path):
    with staged_products(tmp_path / "out") as stage:
        (stage / "manifest.json").write_text("{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"] and (tmp_path / "out" / "manifest.json").exists()


def test_a_failed_block_leaves_the_destination_as_it_was(tmp_path):
    dest = make(tmp_path / "products", **{"manifest.json": "old"})
    with pytest.raises(KeyboardInterrupt):
        with staged_products(dest) as stage:
            (stage / "matrix.npz").write_text("half")
            raise KeyboardInterrupt
    assert snapshot(dest) == {"manifest.json": hashlib.sha256(b"old").hexdigest()}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["products"]


def test_recovery_puts_back_products_a_kill_left_between_the_renames(tmp_path, caplog):
    old = make(tmp_path / ".products-old-4242-abcd", **{"manifest.json": "previous"})
    stale = make(tmp_path / ".products-staging-4242-ef01", **{"matrix.npz": "half"})
    other = make(tmp_path / ".paint-staging-4242-0000")  # another destination's: not ours to touch
    with caplog.at_level(logging.WARNING, logger="acquisition.products.staging"):
        recover(tmp_path / "products")
    assert (tmp_path / "products" / "manifest.json").read_text() == "previous" and not old.exists()
    assert not stale.exists() and other.exists()
    assert "put back the previous products" in caplog.text and f"removing {stale.name}, left by a killed run" in caplog.text


def test_recovery_removes_an_old_folder_once_the_new_products_are_in_place(tmp_path):
    make(tmp_path / "products", **{"manifest.json": "new"})
    old = make(tmp_path / ".products-old-4242-abcd", **{"manifest.json": "previous"})
    recover(tmp_path / "products")
    assert (tmp_path / "products" / "manifest.json").read_text() == "new" and not old.exists()


def test_a_failed_run_into_a_new_out_leaves_no_folders(tmp_path):
    dest = tmp_path / "new" / "deeper" / "products"
    with pytest.raises(ValueError, match="found late"):
        with holding_products(dest), staged_products(dest) as stage:
            assert stage.parent == dest.parent and lock_file(dest).exists()
            raise ValueError("bad input found late")
    assert list(tmp_path.iterdir()) == []


# --- what is gonio's to replace, whose leftovers, one update at a time ---


def test_only_a_folder_of_products_or_an_empty_one_is_replaceable(tmp_path):
    check_replaceable(tmp_path / "new", "--out")  # not there yet: made
    check_replaceable(make(tmp_path / "empty"), "--out")
    check_replaceable(make(tmp_path / "earlier", **{"manifest.json": "{}", "notes.txt": "x"}), "--out")
    check_replaceable(make(tmp_path / "products", **{"notes.txt": "x"}))  # DIR/products is gonio's whatever it holds
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match=r"^--out .*/file: is a file, not a folder for the products$"):
        check_replaceable(tmp_path / "file", "--out")
    with pytest.raises(ValueError, match=r"^.*/file: is a file"):
        check_replaceable(tmp_path / "file")
    other = make(tmp_path / "theirs", **{"notes.txt": "someone's"})
    with pytest.raises(ValueError) as e:
        check_replaceable(other, "--out")
    assert str(e.value).startswith(f"--out {other}: the folder holds other files and no manifest.json")
    assert "give a new or empty folder" in str(e.value) and "\n" not in str(e.value)


def test_leftovers_are_this_destinations_staging_and_old_folders(tmp_path):
    dest = tmp_path / "products"
    ours = [make(tmp_path / ".products-old-7-aa"), make(tmp_path / ".products-staging-7-bb")]
    make(tmp_path / ".paint-staging-7-cc")  # another destination's
    make(tmp_path / "products-staging-7-dd")  # not hidden: not a name gonio makes
    assert leftovers(dest) == sorted(ours)
    assert leftovers(tmp_path / "nowhere" / "products") == []  # no parent yet: nothing left


def test_one_folder_spelled_two_ways_is_one_lock(tmp_path):
    dest = make(tmp_path / "products")
    (tmp_path / "link").symlink_to(tmp_path, target_is_directory=True)
    assert lock_file(tmp_path / "sub" / ".." / "products") == lock_file(tmp_path / "link" / "products") \
        == lock_file(dest) == tmp_path / ".products.lock"


def test_a_second_process_updating_the_products_is_refused_naming_the_first(tmp_path):
    dest = make(tmp_path / "products", **{"manifest.json": "old"})
    code = f"""
        from acquisition.products.staging import holding_products
        held = holding_products({str(dest)!r})
        held.__enter__()
    """
    with holding(code) as proc:
        with pytest.raises(Busy, match=rf"products folder {dest}: in use by PID {proc.pid} .*nothing was written"):
            with holding_products(dest):
                pass
    with holding_products(dest):  # the holder gone: free again
        assert lock_file(dest).exists()
    assert not lock_file(dest).exists() and (dest / "manifest.json").read_text() == "old"


def test_the_products_go_into_the_folder_or_where_out_says(tmp_path):
    assert products_folder(tmp_path) == tmp_path / "products"
    assert products_folder(tmp_path, tmp_path / "a" / "b") == tmp_path / "a" / "b"  # made later, inside tmp_path
    assert not (tmp_path / "a").exists() and not (tmp_path / "products").exists()  # nothing made yet
