"""OpenCVCamera on real VideoCapture sources: short video files written here with cv2.VideoWriter.

There is no webcam on the test machine, so nothing here shows that V4L2 exposure control works
on a device. What is shown: frames are averaged and scaled correctly, a backend that ignores
exposure is refused loudly, and the one set/read-back path (shared by every backend) accepts
values a backend keeps and rejects values it changes — the last through a thin stand-in that
stores the exposure properties in front of a real file capture.
"""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

import drivers.cameras.opencv as opencv_mod
from drivers.cameras import open_camera
from drivers.cameras.opencv import V4L2_EXPOSURE_UNIT, LinearExposureUnit, OpenCVCamera
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError, NotConnectedError
from drivers.roles import Camera, Frame
from simulator.clock import VirtualClock

H, W = 24, 32


def color_frames(n: int) -> list[np.ndarray]:
    """Frame k: B = x + k (a gradient, to catch transposes), G = 100 + 2k, R = 200 + 3k."""
    frames = []
    for k in range(n):
        f = np.empty((H, W, 3), np.uint8)
        f[..., 0] = np.arange(W, dtype=np.uint8)[None, :] + k
        f[..., 1] = 100 + 2 * k
        f[..., 2] = 200 + 3 * k
        frames.append(f)
    return frames


def write_video(path: Path, frames: list[np.ndarray], fourcc: str = "FFV1") -> Path:
    """Write ``frames`` with cv2.VideoWriter (FFV1 is lossless: the content is known exactly)."""
    code = cv2.VideoWriter_fourcc(*fourcc)
    if frames[0].dtype == np.uint16:
        writer = cv2.VideoWriter(str(path), cv2.CAP_FFMPEG, code, 10.0, (W, H),
                                 [cv2.VIDEOWRITER_PROP_DEPTH, cv2.CV_16U, cv2.VIDEOWRITER_PROP_IS_COLOR, 0])
    else:
        writer = cv2.VideoWriter(str(path), code, 10.0, (W, H), frames[0].ndim == 3)
    try:
        assert writer.isOpened(), f"cannot write {fourcc} video {path}"
        for f in frames:
            writer.write(f)
    finally:
        writer.release()
    return path


@pytest.fixture
def video(tmp_path: Path) -> Path:
    return write_video(tmp_path / "frames.avi", color_frames(10))


def file_camera(path: Path, **kwargs: Any) -> OpenCVCamera:
    kwargs.setdefault("exposure_control", False)
    return OpenCVCamera(path, name="file", backend="any", **kwargs)


def test_import_does_not_load_cv2_or_rawpy() -> None:
    code = ("import sys, drivers, drivers.cameras, drivers.cameras.raw_folder, drivers.cameras.gphoto2\n"
            "print('cv2' in sys.modules, 'rawpy' in sys.modules)\n"
            "drivers.cameras.OpenCVCamera\n"
            "print('cv2' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.split() == ["False", "False", "True"]


def test_capture_averages_8bit_frames(video: Path) -> None:
    clock = VirtualClock(start_s=5.0)
    with file_camera(video, clock=clock) as cam:
        assert isinstance(cam, Camera)
        frame = cam.capture(0.01, timeout_s=5.0, frames=3)
    expected = np.mean(np.stack(color_frames(3)).astype(np.float64), axis=0) / 255.0
    assert isinstance(frame, Frame)
    assert frame.data.dtype == np.float64 and frame.data.shape == (H, W, 3)
    np.testing.assert_allclose(frame.data, expected, rtol=0, atol=1e-12)
    assert frame.data[0, 5, 0] == pytest.approx(6 / 255)  # B = x + k at x = 5, mean over k = 0, 1, 2
    m = frame.meta
    assert (m["frames"], m["dtype"], m["shape"], m["channel_order"]) == (3, "uint8", (H, W, 3), "BGR")
    assert m["linear"] is False and "createCalibrateDebevec" in m["response"]
    assert m["exposure_source"] == "stated by caller" and frame.exposure_s == 0.01
    assert np.isnan(frame.gain) and m["saturated_pixels"] == 0
    assert frame.time_s == 5.0 and m["backend"] == "FFMPEG"


def test_successive_captures_read_successive_frames(video: Path) -> None:
    with file_camera(video) as cam:
        cam.capture(0.01, timeout_s=5.0, frames=2)
        second = cam.capture(0.01, timeout_s=5.0, frames=2)
    expected = np.mean(np.stack(color_frames(4)[2:]).astype(np.float64), axis=0) / 255.0
    np.testing.assert_allclose(second.data, expected, rtol=0, atol=1e-12)


def test_16bit_frames_are_linear_over_65535(tmp_path: Path) -> None:
    frames = [np.full((H, W), v, np.uint16) for v in (1000, 1001, 65535)]
    frames[0][0, 0] = 65535
    path = write_video(tmp_path / "gray16.mkv", frames)
    with file_camera(path, convert_rgb=False) as cam:
        frame = cam.capture(0.01, timeout_s=5.0, frames=2)
        last = cam.capture(0.01, timeout_s=5.0, frames=1)
    assert frame.data.shape == (H, W) and frame.meta["dtype"] == "uint16"
    assert frame.data[1, 1] == pytest.approx(1000.5 / 65535, abs=1e-15)
    assert frame.meta["linear"] is True and "response" not in frame.meta
    assert frame.meta["saturated_pixels"] == 1 and last.meta["saturated_pixels"] == H * W
    assert frame.meta["channel_order"] == "gray" and frame.meta["full_scale"] == 65535.0


def test_mjpg_video_source(tmp_path: Path) -> None:
    frames = [np.full((H, W, 3), v, np.uint8) for v in (60, 80)]
    path = write_video(tmp_path / "mjpg.avi", frames, fourcc="MJPG")
    with file_camera(path) as cam:
        frame = cam.capture(0.01, timeout_s=5.0, frames=2)
    # JPEG is lossy (and converts to YCbCr and back): close to 70/255, not equal.
    assert frame.data.mean() == pytest.approx(70 / 255, abs=3 / 255)


def test_end_of_stream_is_an_error_naming_the_device(video: Path) -> None:
    with file_camera(video) as cam:
        with pytest.raises(DeviceError, match=r"camera file: grab\(\) returned False at frame 11 of 11"):
            cam.capture(0.01, timeout_s=5.0, frames=11)


def test_video_file_refuses_exposure_loudly(video: Path) -> None:
    with OpenCVCamera(video, name="file", backend="any") as cam:
        with pytest.raises(DeviceError) as err:
            cam.set_exposure(0.01, 1.0, timeout_s=5.0)
        msg = str(err.value)
        assert msg.startswith("camera file: backend FFMPEG did not take the settings")
        assert "CAP_PROP_EXPOSURE requested 100, read back -1 (set() returned False)" in msg
        assert "CAP_PROP_AUTO_EXPOSURE requested 1" in msg and "CAP_PROP_GAIN requested 1" in msg
        # capture() sets the exposure it is asked for, so it refuses too
        with pytest.raises(DeviceError, match="CAP_PROP_EXPOSURE"):
            cam.capture(0.01, timeout_s=5.0)
        with pytest.raises(LimitError, match=r"exposure 1e-05 s is outside the limits \[0.0001, inf\] s"):
            cam.set_exposure(1e-5, 1.0, timeout_s=5.0)  # rounds to 0 × 100 µs; refused before any write


def test_uncontrolled_camera_refuses_set_exposure(video: Path) -> None:
    with file_camera(video) as cam:
        with pytest.raises(DeviceError, match="exposure_control=False"):
            cam.set_exposure(0.01, 1.0, timeout_s=5.0)


def test_unopenable_sources_are_not_connected(tmp_path: Path) -> None:
    missing = tmp_path / "missing.avi"
    with pytest.raises(NotConnectedError, match=r"camera cam0: cannot open '.*missing.avi' with cv2.CAP_ANY \(no such"):
        OpenCVCamera(missing, name="cam0", backend="any")
    with pytest.raises(NotConnectedError, match="camera cam9: cannot open 97 with cv2.CAP_V4L2"):
        OpenCVCamera(97, name="cam9", backend="v4l2")
    with pytest.raises(ValueError, match="backend must be one of"):
        OpenCVCamera(0, name="x", backend="dshow")


def test_frame_size_not_taken_is_an_error(video: Path) -> None:
    with pytest.raises(DeviceError, match="CAP_PROP_FRAME_WIDTH requested 16, read back 32"):
        file_camera(video, width=16)


# -- the shared set/read-back path, through a stand-in backend ------------------------------

_EXPOSURE_PROPS = (cv2.CAP_PROP_AUTO_EXPOSURE, cv2.CAP_PROP_EXPOSURE, cv2.CAP_PROP_GAIN)


class PropertyBackend:
    """A real file capture behind exposure properties that are stored (optionally clamped)."""

    def __init__(self, real: Any, clamp: dict[int, float] | None = None, block: threading.Event | None = None):
        self.real, self.clamp, self.block = real, clamp or {}, block
        self.props = {cv2.CAP_PROP_AUTO_EXPOSURE: 3.0, cv2.CAP_PROP_EXPOSURE: 50.0, cv2.CAP_PROP_GAIN: 4.0}
        self.grabs = 0

    def set(self, prop: int, value: float) -> bool:
        if prop not in _EXPOSURE_PROPS:
            return self.real.set(prop, value)
        self.props[prop] = min(value, self.clamp.get(prop, np.inf))
        return True

    def get(self, prop: int) -> float:
        return self.props[prop] if prop in _EXPOSURE_PROPS else self.real.get(prop)

    def grab(self) -> bool:
        if self.block is not None:
            self.block.wait(10)
        self.grabs += 1
        return self.real.grab()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)


@pytest.fixture
def backend(monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    made: dict[str, Any] = {"clamp": None, "block": None}
    real_cls = cv2.VideoCapture

    def factory(*args: Any) -> PropertyBackend:
        made["it"] = PropertyBackend(real_cls(*args), made["clamp"], made["block"])
        return made["it"]

    monkeypatch.setattr(opencv_mod.cv2, "VideoCapture", factory)
    return made


def test_exposure_and_gain_set_and_read_back(video: Path, backend: dict[str, Any]) -> None:
    with OpenCVCamera(video, name="uvc", backend="any", settle_frames=2) as cam:
        # 12.34 ms is 123.4 units of 100 µs: rounded to 123, and the rounding reported
        assert cam.set_exposure(0.01234, 2.4, timeout_s=5.0) == (pytest.approx(0.0123), 2.0)
        props = backend["it"].props
        assert (props[cv2.CAP_PROP_AUTO_EXPOSURE], props[cv2.CAP_PROP_EXPOSURE], props[cv2.CAP_PROP_GAIN]) == (
            1.0, 123.0, 2.0)
        frame = cam.capture(0.01234, timeout_s=5.0, frames=2)
        assert backend["it"].grabs == 4  # 2 settle frames discarded after the change
        expected = np.mean(np.stack(color_frames(4)[2:]).astype(np.float64), axis=0) / 255.0
        np.testing.assert_allclose(frame.data, expected, rtol=0, atol=1e-12)
        assert frame.exposure_s == pytest.approx(0.0123) and frame.gain == 2.0
        assert frame.meta["exposure_source"] == "read back" and frame.meta["settle_frames"] == 2
        # same exposure again: nothing re-set, nothing discarded
        cam.capture(0.01234, timeout_s=5.0, frames=1)
        assert backend["it"].grabs == 5
        # a new exposure keeps the last gain
        frame = cam.capture(0.002, timeout_s=5.0, frames=1)
        assert backend["it"].props[cv2.CAP_PROP_EXPOSURE] == 20.0 and frame.gain == 2.0


def test_first_capture_keeps_the_device_gain(video: Path, backend: dict[str, Any]) -> None:
    with OpenCVCamera(video, name="uvc", backend="any") as cam:
        frame = cam.capture(0.005, timeout_s=5.0)
    assert frame.gain == 4.0 and frame.exposure_s == pytest.approx(0.005)


def test_clamped_exposure_fails_loudly(video: Path, backend: dict[str, Any]) -> None:
    backend["clamp"] = {cv2.CAP_PROP_EXPOSURE: 333.0}
    with OpenCVCamera(video, name="uvc", backend="any") as cam:
        with pytest.raises(DeviceError, match=r"camera uvc: .*CAP_PROP_EXPOSURE requested 500, read back 333") as err:
            cam.set_exposure(0.05, 1.0, timeout_s=5.0)
        assert "CAP_PROP_GAIN" not in str(err.value)  # only what was wrong is listed


def test_blocked_read_times_out_and_camera_waits_for_it(video: Path, backend: dict[str, Any]) -> None:
    release = threading.Event()
    backend["block"] = release
    cam = OpenCVCamera(video, name="uvc", backend="any", exposure_control=False)
    try:
        with pytest.raises(DeviceTimeoutError, match=r"camera uvc: capture of 1 frame\(s\) .* within 0.05 s"):
            cam.capture(0.01, timeout_s=0.05)
        with pytest.raises(DeviceError, match="still blocked in the backend"):
            cam.capture(0.01, timeout_s=0.05)
    finally:
        release.set()
        cam.close()  # waits for the blocked read to come back, then releases
    assert not any(t.name.startswith("camera uvc") for t in threading.enumerate())
    with pytest.raises(DeviceError, match="camera uvc: is closed"):
        cam.capture(0.01, timeout_s=1.0)


def test_exposure_units() -> None:
    assert V4L2_EXPOSURE_UNIT.to_backend(0.01) == pytest.approx(100.0)
    assert V4L2_EXPOSURE_UNIT.to_seconds(333) == pytest.approx(0.0333)
    assert LinearExposureUnit(1e-6, quantum=10).to_backend(1e-3) == pytest.approx(1000.0)
    with pytest.raises(ValueError):
        LinearExposureUnit(0.0)


def test_custom_exposure_unit_is_used(video: Path, backend: dict[str, Any]) -> None:
    with OpenCVCamera(video, name="uvc", backend="any", exposure_unit=LinearExposureUnit(1e-6, quantum=10)) as cam:
        assert cam.set_exposure(0.0012345, 1.0, timeout_s=5.0)[0] == pytest.approx(0.00123)
    assert backend["it"].props[cv2.CAP_PROP_EXPOSURE] == 1230.0


def test_open_camera_factory(video: Path) -> None:
    cam = open_camera("opencv", index_or_path=video, name="f", backend="any", exposure_control=False)
    try:
        assert isinstance(cam, OpenCVCamera)
    finally:
        cam.close()
    cam.close()  # idempotent
    with pytest.raises(ValueError, match="unknown camera kind 'webcam'"):
        open_camera("webcam")
