"""The simulated image sensor: radiance → electrons → raw DN, and the raw encodings the
simulated camera delivers.

Sensor model (per pixel, in this order; EMVA 1288's linear camera model):

1. electron rate  r = sensitivity_c · L_c · v  [e⁻/s], L_c the radiance [W/(m² sr)] in the
   pixel's CFA colour c, v the vignetting factor, plus ``dark_current_e_per_s``
   (:func:`electron_rate`);
2. mean electrons μ = r · exposure_s; shot noise: n ~ Poisson(μ); the full well clips n;
3. read noise: + N(0, read_noise_e²) e⁻;
4. conversion: DN = black_level + n · gain / e_per_dn, rounded, clipped to [0, white_level],
   uint16 (2–4: :func:`digitize`).

``sensitivity`` [e⁻ per (W m⁻² sr⁻¹) per s] is the one constant between radiance and charge.
For a lens of f-number N imaging at low magnification it is QE · (λ/hc) · A_pix · π/(4N²)
(the pixel's etendue times photons per joule; :func:`sensitivity_from_optics`); radiance
invariance makes it independent of the working distance. :data:`DEFAULT_SENSITIVITY` is that
value for 5 µm pixels at f/8, QE 0.5, 550 nm: 4.25e5.

Raw encodings: :func:`linearize` (black-subtracted, white level = 1), :func:`demosaic_bgr16`
(OpenCV's bilinear demosaic), :func:`encode_8bit`/:func:`decode_8bit` (a gamma response).
Noise is drawn from a numpy Generator seeded by (seed, key) alone (:func:`noise_rng`).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .dng import CFA_CODES, CFA_PATTERNS

_PLANCK_J_S = 6.62607015e-34
_LIGHT_SPEED_M_S = 299792458.0


def sensitivity_from_optics(pixel_pitch_m: float, f_number: float, quantum_efficiency: float,
                            wavelength_m: float = 550e-9) -> float:
    """Electrons per (W m⁻² sr⁻¹) per second on the optical axis.

    Pixel etendue A_pix · π/(4N²) [m² sr] (thin lens, object far compared with the focal
    length) times quantum efficiency times photons per joule λ/(hc).
    """
    etendue_m2_sr = pixel_pitch_m**2 * math.pi / (4.0 * f_number**2)
    return etendue_m2_sr * quantum_efficiency * wavelength_m / (_PLANCK_J_S * _LIGHT_SPEED_M_S)


DEFAULT_SENSITIVITY = sensitivity_from_optics(5e-6, 8.0, 0.5)
"""4.25e5 e⁻ per (W m⁻² sr⁻¹) per s: 5 µm pixels, f/8, QE 0.5, 550 nm."""


@dataclass(frozen=True)
class Sensor:
    """A linear image sensor (EMVA 1288 model; see the module notes).

    Parameters
    ----------
    sensitivity : float or sequence of 3 floats
        e⁻ per (W m⁻² sr⁻¹) per s, one value or one per colour (R, G, B).
    cfa_pattern : {"RGGB", "BGGR", "GRBG", "GBRG"} or None
        Bayer pattern of the top-left 2×2 block; None for a monochrome sensor.
    black_level_dn : float or sequence of 4 floats
        Offset, DN; one per 2×2 pattern position (row-major) if a sequence.
    white_level_dn : int
        Saturation of the ADC, DN (<= 65535).
    e_per_dn : float
        Conversion gain at ``gain`` = 1, e⁻/DN; at gain g it is e_per_dn / g.
    read_noise_e : float
        RMS read noise, e⁻ (input referred).
    full_well_e : float or None
        Charge capacity, e⁻; None: only the ADC saturates.
    dark_current_e_per_s : float
        Mean dark signal, e⁻/s.
    iso_at_unity_gain : float
        ISO recorded for ``gain`` = 1 (ISO = this · gain).
    mono_weights : sequence of 3 floats
        How a monochrome sensor sums an RGB model's channels.
    """

    sensitivity: float | tuple[float, ...] = DEFAULT_SENSITIVITY
    cfa_pattern: str | None = "RGGB"
    black_level_dn: float | tuple[float, ...] = 512
    white_level_dn: int = 16383
    e_per_dn: float = 1.5
    read_noise_e: float = 3.0
    full_well_e: float | None = 30000.0
    dark_current_e_per_s: float = 0.0
    iso_at_unity_gain: float = 100.0
    mono_weights: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)

    def __post_init__(self) -> None:
        if self.cfa_pattern is not None and self.cfa_pattern.upper() not in CFA_PATTERNS:
            raise ValueError(f"sensor: cfa_pattern must be one of {', '.join(CFA_PATTERNS)} or None, "
                             f"got {self.cfa_pattern!r}")
        if self.cfa_pattern is not None:
            object.__setattr__(self, "cfa_pattern", self.cfa_pattern.upper())
        if not (isinstance(self.white_level_dn, (int, np.integer)) and 0 < self.white_level_dn <= 65535):
            raise ValueError(f"sensor: white_level_dn must be an integer in (0, 65535], got {self.white_level_dn!r}")
        black = self.black_levels()
        if np.any(black < 0) or np.any(black >= self.white_level_dn):
            raise ValueError(f"sensor: black levels {black.tolist()} "
                             f"must lie in [0, white level {self.white_level_dn})")
        sens = np.asarray(self.sensitivity, dtype=float)
        if sens.shape not in ((), (3,)) or np.any(~np.isfinite(sens)) or np.any(sens < 0):
            raise ValueError(f"sensor: sensitivity must be one or 3 finite values >= 0, got {self.sensitivity!r}")
        for key in ("e_per_dn",):
            if not getattr(self, key) > 0:
                raise ValueError(f"sensor: {key} must be > 0, got {getattr(self, key)!r}")
        for key in ("read_noise_e", "dark_current_e_per_s"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"sensor: {key} must be >= 0, got {getattr(self, key)!r}")
        if self.full_well_e is not None and not self.full_well_e > 0:
            raise ValueError(f"sensor: full_well_e must be > 0 or None, got {self.full_well_e!r}")

    def black_levels(self) -> np.ndarray:
        """Black level per 2×2 pattern position, row-major (4,), DN."""
        b = np.asarray(self.black_level_dn, dtype=float)
        if b.ndim == 0:
            return np.full(4, float(b))
        if b.shape != (4,):
            raise ValueError("sensor: black_level_dn must be one value or 4 (one per 2×2 position), "
                             f"got {self.black_level_dn!r}")
        return b

    def black_map(self, height: int, width: int) -> np.ndarray:
        """Black level of every pixel (H, W), DN."""
        return np.tile(self.black_levels().reshape(2, 2), ((height + 1) // 2, (width + 1) // 2))[:height, :width]

    def saturation_e(self, gain: float) -> float:
        """Electrons at which a pixel reads the white level (or the full well, if lower)."""
        adc = (self.white_level_dn - float(self.black_levels().min())) * self.e_per_dn / gain
        return adc if self.full_well_e is None else min(adc, self.full_well_e)


def cfa_colour_map(pattern: str, height: int, width: int) -> np.ndarray:
    """Colour index (0 R, 1 G, 2 B) of every pixel (H, W) for a 2×2 ``pattern``."""
    codes = np.array([CFA_CODES[ch] for ch in pattern.upper()]).reshape(2, 2)
    return np.tile(codes, ((height + 1) // 2, (width + 1) // 2))[:height, :width]


def electron_rate(radiance_w_m2_sr: np.ndarray, sensor: Sensor, vignetting: np.ndarray | None = None) -> np.ndarray:
    """Mean photo-electrons per second (H, W) from radiance (H, W) or (H, W, 3).

    A grey radiance (H, W) stands for the same value in every colour. On a CFA sensor each
    pixel takes its colour's channel (the mosaic); a monochrome sensor sums the channels
    with ``sensor.mono_weights``.
    """
    rad = np.asarray(radiance_w_m2_sr, dtype=float)
    sens = np.asarray(sensor.sensitivity, dtype=float)
    h, w = rad.shape[:2]
    if rad.ndim == 3 and rad.shape[2] != 3:
        raise ValueError(f"sensor: radiance must have 1 or 3 channels (R, G, B), got {rad.shape[2]}")
    if sensor.cfa_pattern is None:
        if rad.ndim == 3:
            rate = rad @ (np.asarray(sensor.mono_weights) * np.broadcast_to(sens, (3,)))
        else:
            rate = rad * float(np.mean(sens))
    else:
        codes = [CFA_CODES[ch] for ch in sensor.cfa_pattern]
        rate = np.empty((h, w))
        for dy in (0, 1):  # four strided assignments, one per pattern position
            for dx in (0, 1):
                c = codes[2 * dy + dx]
                s = float(sens[c]) if sens.ndim else float(sens)
                block = rad[dy::2, dx::2, c] if rad.ndim == 3 else rad[dy::2, dx::2]
                rate[dy::2, dx::2] = block * s
    if vignetting is not None:
        rate = rate * vignetting
    return rate


def noise_rng(seed: int, key: bytes | str | Sequence[int | str]) -> np.random.Generator:
    """A Generator determined by ``seed`` (int >= 0) and ``key`` alone (SHA-256 of the key)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"noise seed must be an integer >= 0, got {seed!r}")
    raw = key if isinstance(key, bytes) else (key.encode() if isinstance(key, str) else repr(tuple(key)).encode())
    words = np.frombuffer(hashlib.sha256(raw).digest(), dtype="<u4")
    return np.random.default_rng(np.random.SeedSequence([int(seed), *(int(x) for x in words)]))


def digitize(mean_e: np.ndarray, sensor: Sensor, gain: float, rng: np.random.Generator | None) -> np.ndarray:
    """Raw DN (H, W) uint16 from mean electrons (H, W): shot noise, full well, read noise,
    conversion, black level, rounding and clipping. ``rng`` None gives the noise-free value."""
    mean_e = np.asarray(mean_e, dtype=float)
    # Above twice the saturation charge a pixel saturates whatever the noise (the Poisson
    # spread √μ is far smaller); capping keeps Generator.poisson in its valid range.
    lam = np.clip(mean_e, 0.0, 2.0 * sensor.saturation_e(gain) + 1000.0)
    if rng is None:
        e = lam
    else:
        e = rng.poisson(lam).astype(float)
    if sensor.full_well_e is not None:
        e = np.minimum(e, sensor.full_well_e)
    if rng is not None and sensor.read_noise_e > 0:
        e = e + sensor.read_noise_e * rng.standard_normal(e.shape)
    dn = sensor.black_map(*e.shape) + e * (gain / sensor.e_per_dn)
    return np.clip(np.rint(dn), 0, sensor.white_level_dn).astype(np.uint16)


def encode_8bit(linear: np.ndarray, gamma: float = 2.2) -> np.ndarray:
    """The 8-bit response of frame8 output: v = round(255 · x^(1/γ)), x in [0, 1] clipped."""
    return np.rint(255.0 * np.clip(linear, 0.0, 1.0) ** (1.0 / gamma)).astype(np.uint8)


def decode_8bit(values: np.ndarray, gamma: float = 2.2) -> np.ndarray:
    """Inverse of :func:`encode_8bit`: x = (v/255)^γ (float64)."""
    return (np.asarray(values, dtype=float) / 255.0) ** gamma


def linearize(raw: np.ndarray, sensor: Sensor) -> np.ndarray:
    """Black-subtracted raw scaled so the white level is 1 (H, W) float64, clipped to [0, 1]."""
    black = sensor.black_map(*raw.shape)
    return np.clip((raw - black) / (sensor.white_level_dn - black), 0.0, 1.0)


def demosaic_bgr16(linear: np.ndarray, pattern: str) -> np.ndarray:
    """OpenCV bilinear demosaic of a linear mosaic in [0, 1] to BGR uint16 (H, W, 3)."""
    import cv2  # only frame output needs OpenCV

    mosaic16 = np.rint(linear * 65535.0).astype(np.uint16)
    return cv2.cvtColor(mosaic16, getattr(cv2, f"COLOR_Bayer{pattern}2BGR"))
