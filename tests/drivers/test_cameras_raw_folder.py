"""RawFolderCamera (drivers/cameras/raw_folder.py): folder watching, with writer threads in virtual time."""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import pytest

from drivers.cameras import RawFolderCamera
from drivers.errors import DeviceError, DeviceTimeoutError, NotConnectedError
from drivers.roles import Camera, RawCapture
from simulator.clock import VirtualClock

from ..waiting import HANG_S


class HandshakeClock(VirtualClock):
    """Virtual time in which a writer thread writes one piece during each of the driver's polls.

    That is the hardest case for a size-stability check: the size changes between every two
    polls until the last piece, so returning early would hand back a partial file.
    """

    def __init__(self) -> None:
        super().__init__()
        self.polls: queue.Queue[None] = queue.Queue()
        self.acks: queue.Queue[None] = queue.Queue()
        self.writer_active = True

    def sleep(self, seconds: float) -> None:
        super().sleep(seconds)
        if self.writer_active:
            self.polls.put(None)
            self.acks.get(timeout=HANG_S)


def start_writer(clock: HandshakeClock, path: Path, pieces: list[bytes], first_mode: str = "ab") -> threading.Thread:
    """Write ``pieces`` to ``path``, one per poll; ``first_mode="wb"`` rewrites an existing file."""
    errors: list[BaseException] = []

    def run() -> None:
        try:
            for i, piece in enumerate(pieces):
                clock.polls.get(timeout=HANG_S)
                with open(path, first_mode if i == 0 else "ab") as f:
                    f.write(piece)
                if i == len(pieces) - 1:
                    clock.writer_active = False
                clock.acks.put(None)
        except BaseException as exc:  # reported by the test, never lost in the thread
            errors.append(exc)
            clock.writer_active = False
            clock.acks.put(None)

    thread = threading.Thread(target=run, name="raw writer", daemon=True)
    thread.errors = errors  # type: ignore[attr-defined]
    thread.start()
    return thread


def join_writer(thread: threading.Thread) -> None:
    thread.join(HANG_S)
    assert not thread.is_alive()
    assert not thread.errors  # type: ignore[attr-defined]


PIECES = [bytes([i]) * (1000 + i) for i in range(6)]


# -- folder mode ----------------------------------------------------------------------------


def test_folder_waits_until_a_file_written_in_pieces_is_complete(tmp_path: Path) -> None:
    watch, dest = tmp_path / "watch", tmp_path / "dest"
    watch.mkdir()
    clock = HandshakeClock()
    writer = start_writer(clock, watch / "IMG_0001.CR2", PIECES)
    try:
        with RawFolderCamera(watch, "tether", destination=dest, poll_s=0.1, clock=clock) as cam:
            assert isinstance(cam, Camera)
            cap = cam.capture(0.02, timeout_s=5.0)
    finally:
        join_writer(writer)
    whole = b"".join(PIECES)
    assert isinstance(cap, RawCapture)
    assert cap.meta["size_bytes"] == len(whole)
    assert cap.path == dest / "IMG_0001.CR2"
    assert cap.path.read_bytes() == whole  # the copy, made when the driver returned
    assert (watch / "IMG_0001.CR2").exists()  # copied, not moved
    assert sorted(p.name for p in dest.iterdir()) == ["IMG_0001.CR2"]  # no temporary left
    assert cap.exposure_s == 0.02 and cap.meta["exposure_source"] == "requested"
    # one poll before the file appears, one per piece, one that sees the size unchanged
    assert cap.meta["wait_s"] == pytest.approx(0.1 * (len(PIECES) + 1))
    assert cap.time_s == pytest.approx(clock.now())


def test_folder_times_out_naming_folder_and_timeout(tmp_path: Path) -> None:
    clock = VirtualClock()
    cam = RawFolderCamera(tmp_path, "tether", poll_s=0.05, clock=clock)
    with pytest.raises(DeviceTimeoutError) as err:
        cam.capture(0.01, timeout_s=0.2)
    assert str(tmp_path) in str(err.value) and "0.2 s" in str(err.value)
    assert "camera tether" in str(err.value)
    assert clock.now() == pytest.approx(0.2)


def test_folder_ignores_preexisting_and_non_raw_files(tmp_path: Path) -> None:
    for name in ["old.cr2", "old2.NEF", "photo.jpg", ".IMG_9.CR2.partial", ".hidden.dng", "x.dng.tmp"]:
        (tmp_path / name).write_bytes(b"x" * 100)
    clock = HandshakeClock()
    # During the wait only non-raw and hidden names are written: still nothing to return.
    writer = start_writer(clock, tmp_path / ".in-progress.arw", PIECES[:2])
    try:
        with pytest.raises(DeviceTimeoutError):
            RawFolderCamera(tmp_path, poll_s=0.1, clock=clock).capture(0.01, timeout_s=1.0)
    finally:
        join_writer(writer)


def test_folder_takes_the_new_file_next_to_preexisting_ones(tmp_path: Path) -> None:
    (tmp_path / "old.raf").write_bytes(b"old")
    clock = HandshakeClock()
    writer = start_writer(clock, tmp_path / "new.RAF", PIECES[:3])
    try:
        cap = RawFolderCamera(tmp_path, poll_s=0.1, clock=clock).capture(0.01, timeout_s=5.0)
    finally:
        join_writer(writer)
    assert cap.path == tmp_path / "new.RAF"
    assert cap.meta["size_bytes"] == sum(map(len, PIECES[:3]))


def test_folder_counts_a_rewritten_file_as_new(tmp_path: Path) -> None:
    # Some tethering tools reuse one file name for every shot.
    (tmp_path / "capture.dng").write_bytes(b"the previous shot")
    clock = HandshakeClock()
    writer = start_writer(clock, tmp_path / "capture.dng", [b"new shot, ", b"second half"], first_mode="wb")
    try:
        cap = RawFolderCamera(tmp_path, poll_s=0.1, clock=clock).capture(0.01, timeout_s=5.0)
    finally:
        join_writer(writer)
    assert cap.path.read_bytes() == b"new shot, second half"
    assert cap.meta["size_bytes"] == len(b"new shot, second half")


def test_folder_reports_a_file_still_growing_at_the_timeout(tmp_path: Path) -> None:
    clock = HandshakeClock()
    writer = start_writer(clock, tmp_path / "slow.nef", PIECES)
    try:
        with pytest.raises(DeviceTimeoutError, match="slow.nef still being written"):
            RawFolderCamera(tmp_path, poll_s=0.1, clock=clock).capture(0.01, timeout_s=0.25)
    finally:
        clock.writer_active = False
        for _ in range(len(PIECES)):
            clock.polls.put(None)  # let the writer finish its pieces
        writer.join(HANG_S)
        assert not writer.is_alive()


def test_folder_move_into_destination(tmp_path: Path) -> None:
    watch, dest = tmp_path / "watch", tmp_path / "dest"
    watch.mkdir()
    dest.mkdir()
    (dest / "IMG_0001.orf").write_bytes(b"an earlier file with the same name")
    clock = HandshakeClock()
    writer = start_writer(clock, watch / "IMG_0001.orf", PIECES[:2])
    try:
        cap = RawFolderCamera(watch, destination=dest, move=True, poll_s=0.1, clock=clock).capture(0.01, 5.0)
    finally:
        join_writer(writer)
    assert cap.path == dest / "IMG_0001_1.orf"  # never overwrites
    assert cap.path.read_bytes() == b"".join(PIECES[:2])
    assert not (watch / "IMG_0001.orf").exists()
    assert cap.meta["source_path"] == str(watch / "IMG_0001.orf")


def test_folder_set_exposure_refuses_and_frames_must_be_one(tmp_path: Path) -> None:
    cam = RawFolderCamera(tmp_path, "tether")
    with pytest.raises(DeviceError, match="folder-watch mode cannot set exposure"):
        cam.set_exposure(0.01, 1.0, timeout_s=1.0)
    with pytest.raises(ValueError, match="frames must be 1"):
        cam.capture(0.01, timeout_s=1.0, frames=3)


def test_folder_missing_is_not_connected(tmp_path: Path) -> None:
    with pytest.raises(NotConnectedError, match="does not exist"):
        RawFolderCamera(tmp_path / "nope", "tether")
