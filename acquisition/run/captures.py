"""One capture step on the detector: how long a reading may take, the meter's integration set
from the campaign, a camera's shot stored in the folder — what the runner and the white
level measurement (:mod:`acquisition.run.white`) both do."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from acquisition.run.journal import write_file_atomically
from drivers.errors import DeviceError, LimitError
from drivers.roles import Detector, Frame, Integrating, RawCapture


def read_timeout_s(exposure_s: float, camera: bool) -> float:
    """How long a reading may take: the exposure, plus the meter's conversion or the camera's
    readout and download, with a margin (a lost reply must not stall a campaign long)."""
    return (30.0 if camera else 2.0) + 2.0 * exposure_s


def set_integration(detector, campaign) -> float | None:
    """A meter's integration time set from the campaign's exposure (drivers.roles.Integrating),
    before anything moves; returns the time the meter took (None: not a meter that integrates).
    An exposure the meter cannot take is a ValueError naming the campaign key."""
    if not (isinstance(detector, Detector) and isinstance(detector, Integrating)):
        return None
    exposure = campaign.exposures_s[0]
    try:
        got = detector.set_integration_s(exposure)
    except LimitError as exc:
        raise ValueError(f"{campaign.path}: capture.exposures_s: {exposure:g} s cannot be the detector's "
                         f"integration time: {exc}") from exc
    return float(exposure if got is None else got)


def store_capture(shot, target: Path, bench=None) -> Path:
    """A camera's shot written atomically as ``target`` + the raw file's suffix (or ``.npy``
    for a frame); with the ``bench`` given, a simulated camera's scratch file is removed once
    copied (:meth:`acquisition.run.bench.Bench.discard_scratch`)."""
    if isinstance(shot, RawCapture):
        source = Path(shot.path)
        out = target.with_name(target.name + source.suffix.lower())
        write_file_atomically(out, source.read_bytes())
        if bench is not None:
            bench.discard_scratch(source)
        return out
    if isinstance(shot, Frame):
        buf = io.BytesIO()
        np.save(buf, np.asarray(shot.data, dtype=np.float32))
        out = target.with_name(target.name + ".npy")
        write_file_atomically(out, buf.getvalue())
        return out
    raise DeviceError("camera", f"capture returned {type(shot).__name__}, expected a Frame or RawCapture")
