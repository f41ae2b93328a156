"""The simulated camera: a device that satisfies the :class:`~drivers.roles.Camera` role,
rendering the sample it is pointed at (:mod:`simulator.render`) through a simulated sensor
(:mod:`simulator.sensor`) and delivering DNG files or frames.

Noise is drawn from a numpy Generator seeded by (seed, key) (:func:`~simulator.sensor.noise_rng`);
the device keys every frame by its configuration (pose, light, exposure, gain), by how many
times that configuration was captured before, and by the frame's index in an average — so
the same seed gives the same images whatever order the captures come in.

The sensor's names (:class:`~simulator.sensor.Sensor`, :func:`~simulator.sensor.digitize`,
:func:`~simulator.sensor.noise_rng`, …) are importable from here too.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from drivers.clock import Clock
from drivers.errors import DeviceError, DeviceTimeoutError, LimitError
from drivers.roles import Frame, RawCapture

from .dng import write_dng
from .render import CameraPose, Intrinsics, PointLight, RenderResult, Texture, Vignetting, render_sample
from .sensor import (  # noqa: F401 (the sensor's names, re-exported)
    DEFAULT_SENSITIVITY,
    Sensor,
    cfa_colour_map,
    decode_8bit,
    demosaic_bgr16,
    digitize,
    electron_rate,
    encode_8bit,
    linearize,
    noise_rng,
    sensitivity_from_optics,
)

log = logging.getLogger(__name__)


PoseSource = Callable[[], tuple[CameraPose, "PointLight | np.ndarray | Sequence[float] | None"]]
"""Returns the current camera pose and the light: a :class:`PointLight`, a position (m,
with the camera's ``light_intensity_w_sr``) or None (light off)."""

OUTPUTS = ("dng", "frame8", "frame16")


@dataclass
class _Settings:
    exposure_s: float
    gain: float
    repeats: dict[bytes, int] = field(default_factory=dict)


class SimulatedCamera:
    """A :class:`~drivers.roles.Camera` that renders the sample it is pointed at.

    Parameters
    ----------
    model : processing.models.BRDF
        The sample's BRDF (grey or RGB).
    pose_source : callable
        :data:`PoseSource`, called once per capture (the camera holds still while exposing).
    clock : Clock
        Advanced by exposure + ``readout_s`` per frame (a VirtualClock in simulations).
    intrinsics : Intrinsics
        Default 320 × 240 px, f = 400 px, centred.
    sensor : Sensor
    folder : path-like, optional
        Where DNG files go (required for ``output="dng"``); created if missing.
    output : {"dng", "frame8", "frame16"}
        "dng": a DNG per capture, returned as RawCapture. "frame16": Frame of linear,
        black-subtracted, demosaiced (BGR, OpenCV order; gray for a mono sensor) data in
        [0, 1] (16-bit values / 65535, white level = 1). "frame8": the same through
        :func:`encode_8bit` (gamma ``gamma_8bit``), values / 255, ``meta["linear"]`` False.
    seed : int
        Noise seed (see the module notes).
    name : str
        Device name, used in errors (``"camera <name>"``) and file names.
    sample_size_m : float
        Side of the square sample, m.
    light_intensity_w_sr : float or array (3,)
        Radiant intensity used when ``pose_source`` gives a bare light position, W/sr.
    vignetting : Vignetting
    exposure_limits_s, gain_limits : (float, float)
        Accepted ranges of exposure (s) and analog gain (1 = ``sensor.e_per_dn``).
    readout_s : float
        Time per frame beyond the exposure, s.
    gamma_8bit : float
        γ of the 8-bit response.
    texture : callable, optional
        Albedo texture on the sample (:data:`~simulator.render.Texture`).
    supersample : int
        Sub-pixel rays per axis (anti-aliasing).
    """

    def __init__(self, model, pose_source: PoseSource, clock: Clock, *,
                 intrinsics: Intrinsics | None = None, sensor: Sensor = Sensor(),
                 folder: str | os.PathLike[str] | None = None, output: str = "dng", seed: int = 0,
                 name: str = "sim", sample_size_m: float = 0.05, light_intensity_w_sr: float | Sequence[float] = 1.0,
                 vignetting: Vignetting = Vignetting(), exposure_limits_s: tuple[float, float] = (1e-5, 30.0),
                 gain_limits: tuple[float, float] = (1.0, 16.0), readout_s: float = 0.05,
                 gamma_8bit: float = 2.2, texture: Texture | None = None, supersample: int = 1) -> None:
        self.name = name
        self._device = f"camera {name}"
        if output not in OUTPUTS:
            raise ValueError(f"{self._device}: output must be one of {', '.join(OUTPUTS)}, got {output!r}")
        if output == "dng" and sensor.cfa_pattern is None:
            raise ValueError(f"{self._device}: a DNG needs a CFA sensor; use frame8/frame16 for a mono sensor")
        if output == "dng" and folder is None:
            raise ValueError(f"{self._device}: output='dng' needs a folder")
        noise_rng(seed, b"")  # validates the seed
        self.model, self.pose_source, self.clock = model, pose_source, clock
        self.intrinsics = intrinsics or Intrinsics.centred(320, 240, 400.0)
        if output == "dng" and (self.intrinsics.width % 2 or self.intrinsics.height % 2):
            raise ValueError(f"{self._device}: DNG output needs an even image size, "
                             f"got {self.intrinsics.width}x{self.intrinsics.height}")
        self.sensor, self.output, self.seed = sensor, output, int(seed)
        self.folder = None if folder is None else Path(folder)
        self.sample_size_m, self.vignetting = float(sample_size_m), vignetting
        self.light_intensity_w_sr = np.asarray(light_intensity_w_sr, dtype=float)
        self.exposure_limits_s = (float(exposure_limits_s[0]), float(exposure_limits_s[1]))
        self.gain_limits = (float(gain_limits[0]), float(gain_limits[1]))
        self.readout_s, self.gamma_8bit = float(readout_s), float(gamma_8bit)
        self.texture, self.supersample = texture, supersample
        self._settings = _Settings(min(max(1e-2, self.exposure_limits_s[0]), self.exposure_limits_s[1]),
                                   self.gain_limits[0])
        self._closed = False
        self._count = 0
        self._cache: tuple[tuple[bytes, int], RenderResult, np.ndarray] | None = None
        self.last_render: RenderResult | None = None
        """Geometry and radiance of the last capture (ground truth for tests and processing)."""

    def __repr__(self) -> str:
        return f"SimulatedCamera(name={self.name!r}, output={self.output!r}, model={self.model!r})"

    def new_visit(self) -> None:
        """Start the repeat count afresh: the next capture of a scene is its repeat 0 again.

        The simulated bench calls this whenever the arms move or the light switches, so that
        a re-measured configuration reads the same values whatever was measured before — as
        the photocell does, and as a resumed campaign needs."""
        self._settings.repeats.clear()

    def __enter__(self) -> "SimulatedCamera":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Nothing to make safe; later calls raise."""
        self._closed = True

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError(self._device, "is closed")

    def set_exposure(self, exposure_s: float, gain: float, timeout_s: float = 1.0) -> tuple[float, float]:
        """Set exposure [s] and analog gain; returns them as read back (exactly as set).

        Raises
        ------
        LimitError
            Either value is outside ``exposure_limits_s`` / ``gain_limits`` (or not finite).
        """
        self._check_open()
        lo, hi = self.exposure_limits_s
        if not (math.isfinite(exposure_s) and lo <= exposure_s <= hi):
            raise LimitError(self._device, "exposure", exposure_s, lo, hi, "s")
        glo, ghi = self.gain_limits
        if not (math.isfinite(gain) and glo <= gain <= ghi):
            raise LimitError(self._device, "gain", gain, glo, ghi)
        self._settings.exposure_s, self._settings.gain = float(exposure_s), float(gain)
        return self._settings.exposure_s, self._settings.gain

    def capture(self, exposure_s: float, timeout_s: float, frames: int = 1) -> Frame | RawCapture:
        """Expose ``frames`` frames at ``exposure_s`` (and the last gain set) and read out.

        Returns
        -------
        RawCapture or Frame
            As ``output`` says. ``meta`` records exposure, gain, e⁻/DN, ISO, sensitivity
            (e⁻ per (W m⁻² sr⁻¹) per s, for turning DN back into radiance), black levels
            (per 2×2 position), white level, CFA pattern, seed, noise key, repeat index,
            saturated pixel count and the ground-truth pose and light; Frames also carry
            ``meta["saturated_mask"]`` (H, W) — pixels at the white level in any frame.

        Raises
        ------
        LimitError
            ``exposure_s`` outside the limits.
        DeviceTimeoutError
            frames × (exposure + readout) exceeds ``timeout_s`` (the clock advances by
            ``timeout_s``, as a real wait would).
        """
        self._check_open()
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ValueError(f"{self._device}: frames must be an integer >= 1, got {frames!r}")
        if self.output == "dng" and frames != 1:
            raise ValueError(f"{self._device}: a raw capture is one file; frames must be 1, got {frames}")
        if exposure_s != self._settings.exposure_s:
            self.set_exposure(exposure_s, self._settings.gain)
        exposure_s, gain = self._settings.exposure_s, self._settings.gain
        duration_s = frames * (exposure_s + self.readout_s)
        if duration_s > timeout_s:
            self.clock.sleep(timeout_s)
            raise DeviceTimeoutError(self._device, f"{frames} frame(s) of {exposure_s:g} s "
                                                   f"+ {self.readout_s:g} s readout need {duration_s:g} s, "
                                                   f"more than the timeout {timeout_s:g} s")
        pose, light = self._scene()
        scene_key = _scene_key(pose, light)
        # a swapped sample (e.g. a white reference behind a proxy's ``current``) re-renders
        cache_key = (scene_key, id(getattr(self.model, "current", self.model)))
        if self._cache is None or self._cache[0] != cache_key:
            result = render_sample(self.model, self.intrinsics, pose, light, self.sample_size_m,
                                   texture=self.texture, supersample=self.supersample)
            rate = electron_rate(result.radiance_w_m2_sr, self.sensor, self.vignetting.factor(self.intrinsics))
            rate = rate + self.sensor.dark_current_e_per_s
            self._cache = (cache_key, result, rate)
        _, result, rate = self._cache
        self.last_render = result
        # The output mode is not part of the key: it changes how a frame is delivered, not
        # what the sensor collected.
        config = hashlib.sha256(scene_key + _floats([exposure_s, gain])).digest()
        repeat = self._settings.repeats.get(config, 0)
        self._settings.repeats[config] = repeat + 1
        time_start_s = self.clock.now()
        mean_e = rate * exposure_s
        raws = []
        for j in range(frames):  # a loop over frames of an average, not over pixels
            key = config + repeat.to_bytes(8, "little") + j.to_bytes(8, "little")
            raws.append(digitize(mean_e, self.sensor, gain, noise_rng(self.seed, key)))
            self.clock.sleep(exposure_s + self.readout_s)
        saturated = np.zeros(raws[0].shape, dtype=bool)
        for raw in raws:
            saturated |= raw >= self.sensor.white_level_dn
        meta: dict[str, Any] = {
            "device": self._device, "output": self.output, "exposure_s": exposure_s, "gain": gain,
            "e_per_dn": self.sensor.e_per_dn / gain, "iso": self.sensor.iso_at_unity_gain * gain,
            "sensitivity": np.asarray(self.sensor.sensitivity, dtype=float).tolist(),
            "black_level_dn": self.sensor.black_levels().tolist(), "white_level_dn": self.sensor.white_level_dn,
            "cfa_pattern": self.sensor.cfa_pattern, "seed": self.seed, "noise_key": config.hex(), "repeat": repeat,
            "frames": frames, "saturated_pixels": int(saturated.sum()), "time_start_s": time_start_s,
            "camera_position_m": pose.position_m.tolist(), "rvec": pose.rvec.tolist(), "tvec": pose.tvec.tolist(),
            "light_position_m": None if light is None else light.position_m.tolist(),
            "light_intensity_w_sr": None if light is None else np.asarray(light.intensity_w_sr).tolist(),
        }
        if self.output == "dng":
            path = self._write(raws[0], exposure_s, gain)
            self._count += 1
            return RawCapture(path=path, exposure_s=exposure_s, time_s=self.clock.now(), meta=meta)
        self._count += 1
        data = self._frame_data(raws)
        meta.update({"saturated_mask": saturated, "linear": self.output == "frame16",
                     "channel_order": "gray" if self.sensor.cfa_pattern is None else "BGR",
                     "full_scale": 65535.0 if self.output == "frame16" else 255.0})
        if self.output == "frame8":
            meta["response"] = (f"v = round(255 * x**(1/{self.gamma_8bit:g})), x linear in [0, 1] "
                                "(simulator.sensor.encode_8bit)")
        return Frame(data=data, exposure_s=exposure_s, gain=gain, time_s=self.clock.now(), meta=meta)

    def _scene(self) -> tuple[CameraPose, PointLight | None]:
        pose, light = self.pose_source()
        if not isinstance(pose, CameraPose):
            raise TypeError(f"{self._device}: pose_source must return (CameraPose, light), got {type(pose).__name__}")
        if light is not None and not isinstance(light, PointLight):
            light = PointLight(np.asarray(light, dtype=float), self.light_intensity_w_sr)
        return pose, light

    def _frame_data(self, raws: list[np.ndarray]) -> np.ndarray:
        total = None
        for raw in raws:
            lin = linearize(raw, self.sensor)
            img16 = np.rint(lin * 65535.0).astype(np.uint16) if self.sensor.cfa_pattern is None \
                else demosaic_bgr16(lin, self.sensor.cfa_pattern)
            if self.output == "frame8":
                img = encode_8bit(img16 / 65535.0, self.gamma_8bit).astype(float) / 255.0
            else:
                img = img16 / 65535.0
            total = img if total is None else total + img
        assert total is not None  # capture takes frames >= 1
        return total / len(raws)

    def _write(self, raw: np.ndarray, exposure_s: float, gain: float) -> Path:
        assert self.folder is not None
        self.folder.mkdir(parents=True, exist_ok=True)
        n = self._count
        while True:
            path = self.folder / f"{self.name}_{n:06d}.dng"
            if not path.exists():
                break
            n += 1
        write_dng(path, raw, cfa_pattern=self.sensor.cfa_pattern or "RGGB", black_level_dn=self.sensor.black_levels(),
                  white_level_dn=self.sensor.white_level_dn, exposure_s=exposure_s,
                  iso=self.sensor.iso_at_unity_gain * gain, camera_model=f"gonio simulated camera {self.name}")
        log.info("%s: wrote %s (%g s, gain %g)", self._device, path, exposure_s, gain)
        return path


def _floats(values) -> bytes:
    # Rounded to 12 digits so that round-off between two ways of computing the same pose
    # does not change the noise; +0.0 turns −0.0 into 0.0.
    return (np.round(np.asarray(values, dtype=float).ravel(), 12) + 0.0).tobytes()


def _scene_key(pose: CameraPose, light: PointLight | None) -> bytes:
    parts = [_floats(pose.rotation), _floats(pose.position_m)]
    if light is None:
        parts.append(b"dark")
    else:
        parts += [_floats(light.position_m), _floats(light.intensity_w_sr)]
    return b"|".join(parts)
