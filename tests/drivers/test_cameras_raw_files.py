"""What the raw cameras share (drivers/cameras/raw_files.py): raw file names and the atomic transfer, on real files."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.cameras.raw_files import RAW_EXTENSIONS, is_raw_file, transfer_atomically


@pytest.mark.parametrize("name", ["IMG_0001.CR2", "img.cr2", "a.b.NEF", "shot.Dng", "x.arw", "folder.v2/IMG.raf"])
def test_raw_suffixes_are_recognised_whatever_their_case(name: str) -> None:
    assert is_raw_file(name) and is_raw_file(Path(name))


@pytest.mark.parametrize("name", ["photo.jpg", "IMG_0001.CR2.partial", "x.dng.tmp", "README", "cr2",
                                  ".IMG_0001.CR2", ".hidden.dng", "dir.dng/notes.txt"])
def test_other_suffixes_and_hidden_names_are_not_raw(name: str) -> None:
    # a hidden name is how tethering tools (and transfer_atomically) write a file still incomplete
    assert not is_raw_file(name)


def test_every_listed_suffix_is_lower_case_and_matches_in_upper_case() -> None:
    assert all(s == s.lower() and s.startswith(".") for s in RAW_EXTENSIONS)
    assert all(is_raw_file(f"IMG_1{s.upper()}") for s in RAW_EXTENSIONS)


def test_transfer_atomically_copies_whole_file_under_a_fresh_name(tmp_path: Path) -> None:
    src = tmp_path / "a.dng"
    src.write_bytes(b"0123456789" * 1000)
    dest = tmp_path / "out"
    first = transfer_atomically(src, dest, "a.dng", move=False)
    second = transfer_atomically(src, dest, "a.dng", move=False)
    assert (first.name, second.name) == ("a.dng", "a_1.dng")
    assert first.read_bytes() == second.read_bytes() == src.read_bytes()
    assert sorted(p.name for p in dest.iterdir()) == ["a.dng", "a_1.dng"]


def test_move_takes_the_source_away_and_leaves_no_temporary(tmp_path: Path) -> None:
    src = tmp_path / "watch" / "IMG_7.NEF"
    src.parent.mkdir()
    data = bytes(range(256)) * 40
    src.write_bytes(data)
    dest = tmp_path / "deep" / "er" / "out"  # made, parents included
    final = transfer_atomically(src, dest, "IMG_7.NEF", move=True)
    assert final == dest / "IMG_7.NEF" and final.read_bytes() == data
    assert not src.exists()
    assert [p.name for p in dest.iterdir()] == ["IMG_7.NEF"]


def test_an_existing_file_is_never_overwritten_and_suffixes_count_up(tmp_path: Path) -> None:
    dest = tmp_path / "out"
    dest.mkdir()
    for name, text in (("shot.orf", b"first"), ("shot_1.orf", b"second")):
        (dest / name).write_bytes(text)
    src = tmp_path / "shot.orf"
    src.write_bytes(b"third")
    final = transfer_atomically(src, dest, "shot.orf", move=False)
    assert final.name == "shot_2.orf" and final.read_bytes() == b"third"
    assert (dest / "shot.orf").read_bytes() == b"first" and (dest / "shot_1.orf").read_bytes() == b"second"
    assert src.read_bytes() == b"third"  # a copy leaves the source


def test_an_empty_file_is_transferred_as_an_empty_file(tmp_path: Path) -> None:
    src = tmp_path / "empty.dng"
    src.touch()
    final = transfer_atomically(src, tmp_path / "out", "empty.dng", move=False)
    assert final.read_bytes() == b""


def test_a_missing_source_fails_and_leaves_the_destination_empty(tmp_path: Path) -> None:
    dest = tmp_path / "out"
    with pytest.raises(FileNotFoundError):
        transfer_atomically(tmp_path / "gone.dng", dest, "gone.dng", move=False)
    assert list(dest.iterdir()) == []
