"""Radiometric calibration, the shared parts (calibration.radiometric): camera frames read as
planes in DN above black and stacked by exposure. The calibrations themselves: test_dark.py,
test_linearity.py, test_flatfield.py."""

import numpy as np
import pytest

pytest.importorskip("rawpy")

from calibration.files import CalibrationError
from simulator.dng import write_dng

from .radiometric_frames import SENSOR, H, W, load, write_frames


def test_frames_of_different_sizes_are_refused(tmp_path):
    a = write_frames(tmp_path, SENSOR, lambda t: np.full((H, W), 100.0), [0.1], 1, "a")[0]
    b = tmp_path / "small.dng"
    write_dng(b, np.full((64, 64), 600, np.uint16), cfa_pattern="RGGB", black_level_dn=512, white_level_dn=16383,
              exposure_s=0.1, iso=100)
    with pytest.raises(CalibrationError, match=r"small.dng: frame of 64x64 px"):
        load([a, b])
