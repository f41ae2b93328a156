"""GPhoto2Camera (drivers/cameras/gphoto2.py): raw files through the gphoto2 tool, here a fake one on PATH."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from drivers.cameras import GPhoto2Camera, open_camera
from drivers.cameras.gphoto2 import parse_get_config, parse_shutter_speed
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, NotConnectedError
from drivers.roles import Camera

from ..waiting import HANG_S, NO_REPLY_S

FAKE_GPHOTO2 = Path(__file__).with_name("camera_fake_gphoto2.py")

SHUTTER_CHOICES = ["bulb", "30", "2.5", "1", "0.3", "1/4", "1/60", "1/100", "1/125", "1/4000"]


class FakeGPhoto2:
    def __init__(self, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
        bin_dir = tmp_path / "bin"
        bin_dir.mkdir()
        exe = bin_dir / "gphoto2"
        exe.write_text(f"#!{sys.executable}\n" + FAKE_GPHOTO2.read_text())
        exe.chmod(0o755)
        self.exe = exe
        self.state_path = tmp_path / "camera.json"
        self.log_path = tmp_path / "calls.jsonl"
        self.log_path.touch()
        self.write({
            "log": str(self.log_path), "counter": 41, "capture_suffixes": ["CR2"], "ignore": [],
            "config": {
                "shutterspeed": {"current": "1/60", "choices": SHUTTER_CHOICES, "readonly": False},
                "iso": {"current": "100", "choices": ["Auto", "100", "200", "400"], "readonly": False},
            },
        })
        monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
        monkeypatch.setenv("GONIO_FAKE_GPHOTO2_STATE", str(self.state_path))

    def read(self) -> dict:
        return json.loads(self.state_path.read_text())

    def write(self, state: dict) -> None:
        self.state_path.write_text(json.dumps(state))

    def update(self, **changes: object) -> None:
        self.write({**self.read(), **changes})

    def calls(self) -> list[list[str]]:
        return [json.loads(line) for line in self.log_path.read_text().splitlines()]


@pytest.fixture
def fake(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> FakeGPhoto2:
    return FakeGPhoto2(tmp_path, monkeypatch)


def test_gphoto2_missing_is_not_connected(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty directory
    with pytest.raises(NotConnectedError) as err:
        GPhoto2Camera(tmp_path / "out", "dslr")
    assert "gphoto2" in str(err.value) and "PATH" in str(err.value) and "camera dslr" in str(err.value)


def test_gphoto2_set_exposure_writes_and_reads_back(fake: FakeGPhoto2, tmp_path: Path) -> None:
    cam = open_camera("gphoto2", destination=tmp_path / "out", name="dslr", port="usb:001,004")
    assert isinstance(cam, GPhoto2Camera) and isinstance(cam, Camera)
    assert cam.set_exposure(0.01, 200, timeout_s=HANG_S) == (0.01, 200.0)
    exe = str(fake.exe)
    assert fake.calls() == [
        ["--port", "usb:001,004", "--get-config", "shutterspeed"],
        ["--port", "usb:001,004", "--set-config-value", "shutterspeed=1/100", "--set-config-value", "iso=200"],
        ["--port", "usb:001,004", "--get-config", "shutterspeed"],
        ["--port", "usb:001,004", "--get-config", "iso"],
    ]
    assert cam.command("--summary") == [exe, "--port", "usb:001,004", "--summary"]
    assert fake.read()["config"]["shutterspeed"]["current"] == "1/100"


def test_gphoto2_capture_downloads_raw_and_companion(fake: FakeGPhoto2, tmp_path: Path) -> None:
    fake.update(capture_suffixes=["CR2", "JPG"])
    out = tmp_path / "out"
    cam = GPhoto2Camera(out, "dslr")
    cam.set_exposure(0.25, 400, timeout_s=HANG_S)
    cap = cam.capture(0.25, timeout_s=HANG_S)
    # the exposure was already set: no further config calls, just the capture
    capture_call = fake.calls()[-1]
    assert len(fake.calls()) == 5
    assert capture_call[:3] == ["--capture-image-and-download", "--force-overwrite", "--filename"]
    assert capture_call[3].endswith("%f.%C") and Path(capture_call[3]).parent.parent == out
    assert cap.path == out / "IMG_0042.CR2"
    assert cap.path.read_bytes() == b"CR2 data of IMG_0042 at 1/4"
    assert cap.meta["companions"] == [str(out / "IMG_0042.JPG")]
    assert cap.exposure_s == 0.25 and cap.meta["shutterspeed"] == "1/4" and cap.meta["iso"] == 400.0
    assert sorted(p.name for p in out.iterdir()) == ["IMG_0042.CR2", "IMG_0042.JPG"]  # temp dir removed
    # a new exposure is set before the next capture, ISO kept
    cap2 = cam.capture(1 / 125, timeout_s=HANG_S)
    assert cap2.exposure_s == pytest.approx(0.008) and cap2.path.name == "IMG_0043.CR2"
    assert ["--set-config-value", "shutterspeed=1/125", "--set-config-value", "iso=400"] in fake.calls()


def test_gphoto2_ignored_setting_fails_loudly(fake: FakeGPhoto2, tmp_path: Path) -> None:
    fake.update(ignore=["iso"])
    cam = GPhoto2Camera(tmp_path / "out", "dslr")
    with pytest.raises(DeviceError) as err:
        cam.set_exposure(0.01, 400, timeout_s=HANG_S)
    assert "iso requested '400', read back '100'" in str(err.value)


def test_gphoto2_exposure_must_be_a_listed_speed(fake: FakeGPhoto2, tmp_path: Path) -> None:
    cam = GPhoto2Camera(tmp_path / "out", "dslr")
    with pytest.raises(DeviceError, match=r"0.009 s is not one of .* nearest: 1/100 \(0.01 s\), 1/125"):
        cam.set_exposure(0.009, 100, timeout_s=HANG_S)
    with pytest.raises(LimitError, match="exposure 60 s is outside the limits"):
        cam.set_exposure(60.0, 100, timeout_s=HANG_S)
    assert not any("--set-config-value" in call for call in fake.calls())  # nothing was written


def test_gphoto2_read_only_shutter_and_tool_errors(fake: FakeGPhoto2, tmp_path: Path) -> None:
    state = fake.read()
    state["config"]["shutterspeed"]["readonly"] = True
    fake.write(state)
    cam = GPhoto2Camera(tmp_path / "out", "dslr")
    with pytest.raises(DeviceError, match="read-only: put the camera in manual"):
        cam.set_exposure(0.01, 100, timeout_s=HANG_S)
    fake.update(fail="Could not detect any camera")
    with pytest.raises(DeviceError, match=r"exit 1\): \*\*\* Error: Could not detect any camera"):
        cam.set_exposure(0.01, 100, timeout_s=HANG_S)


def test_gphoto2_capture_without_raw_file(fake: FakeGPhoto2, tmp_path: Path) -> None:
    fake.update(capture_suffixes=["JPG"])
    cam = GPhoto2Camera(tmp_path / "out", "dslr")
    with pytest.raises(DeviceError, match="downloaded IMG_0042.JPG but no raw file"):
        cam.capture(0.01, timeout_s=HANG_S)
    assert list((tmp_path / "out").iterdir()) == []


def test_gphoto2_hanging_capture_times_out(fake: FakeGPhoto2, tmp_path: Path) -> None:
    fake.update(hang="--capture-image-and-download")
    cam = GPhoto2Camera(tmp_path / "out", "dslr")
    cam.set_exposure(0.01, 100, timeout_s=HANG_S)
    with pytest.raises(DeviceTimeoutError, match="capture did not finish within"):
        cam.capture(0.01, timeout_s=NO_REPLY_S)  # the fake never finishes: a slow machine only waits longer
    assert list((tmp_path / "out").iterdir()) == []


def test_parsers() -> None:
    assert [parse_shutter_speed(s) for s in ["1/100", "0.3", "30", '2.5"', "1/4000s", "bulb", "Auto", "0"]] == [
        0.01, 0.3, 30.0, 2.5, 0.00025, None, None, None]
    entry = parse_get_config("iso", "Label: ISO Speed\nReadonly: 0\nType: RADIO\nCurrent: 200\n"
                                    "Choice: 0 Auto\nChoice: 1 100\nChoice: 2 200\nEND\n")
    assert (entry.current, entry.choices, entry.readonly) == ("200", ("Auto", "100", "200"), False)
    with pytest.raises(ValueError, match="no 'Current:' line"):
        parse_get_config("iso", "*** Error: no such entry ***")
