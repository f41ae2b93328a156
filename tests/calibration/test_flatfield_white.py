"""The white standard's reflectance (calibration.flatfield's WhiteReference): a constant, a BRF
table interpolated and mirrored by reciprocity, bad tables named by line, the calibration file.
Applied to a campaign: test_radiometric_references.py."""

import numpy as np
import pytest

from calibration.files import CalibrationError
from calibration.flatfield import WhiteReference, load_white, save_white, white_from_table
from drivers.config import ConfigError


def spectralon_like(ti, to):
    """A symmetric, smooth BRF: 0.98 at normal, rising towards grazing (like Spectralon's)."""
    return 0.98 + 2e-5 * (np.asarray(ti) ** 2 + np.asarray(to) ** 2) / 2


def write_table(path, points):
    lines = ["# Spectralon SRS-99 certificate, principal plane", "theta_i_deg,theta_o_deg,brf"]
    lines += [f"{a:g},{b:g},{spectralon_like(a, b):.6f}" for a, b in points]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_constant_white_is_its_reflectance_everywhere():
    w = WhiteReference("SRS-99", 0.99)
    assert np.all(w([0.0, 30.0, 60.0], [45.0, 0.0, 10.0]) == 0.99)
    with pytest.raises(CalibrationError, match=r"reflectance 1.2: expected a number in \(0, 1\]"):
        WhiteReference("x", 1.2)


def test_a_brf_table_is_interpolated_and_mirrored_by_reciprocity(tmp_path):
    grid = [(a, b) for a in range(0, 80, 10) for b in range(0, 80, 10) if a <= b]  # only theta_i <= theta_o given
    w = white_from_table(write_table(tmp_path / "brf.csv", grid))
    assert w(20.0, 50.0) == pytest.approx(spectralon_like(20, 50), abs=1e-6)  # a node
    assert w(50.0, 20.0) == pytest.approx(spectralon_like(50, 20), abs=1e-6)  # its mirror image, not in the file
    ti, to = np.meshgrid(np.linspace(0, 70, 15), np.linspace(0, 70, 15))
    assert np.abs(w(ti, to) - spectralon_like(ti, to)).max() < 2e-3  # linear between 10-degree nodes
    with pytest.raises(ValueError, match=r"theta_i 75 deg.*outside the table"):
        w(75.0, 10.0)


def test_brf_tables_with_bad_contents_are_refused_naming_the_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("theta_i_deg,theta_o_deg,brf\n0,10,0.98\n0,20,abc\n")
    with pytest.raises(CalibrationError, match=r"bad.csv: data line 3: brf = 'abc' is not a number"):
        white_from_table(bad)
    bad.write_text("theta_i,theta_o_deg,brf\n0,10,0.98\n")
    with pytest.raises(CalibrationError, match="expected the columns theta_i_deg, theta_o_deg, brf"):
        white_from_table(bad)
    bad.write_text("theta_i_deg,theta_o_deg,brf\n0,0,0.98\n10,10,0.99\n20,20,0.99\n")
    with pytest.raises(CalibrationError, match="lie on one line"):
        white_from_table(bad)
    bad.write_text("theta_i_deg,theta_o_deg,brf\n0,0,0.98\n10,95,0.99\n20,20,0.99\n")
    with pytest.raises(CalibrationError, match=r"theta_o_deg 95.0 \(row 2\): expected degrees in \[0, 90\)"):
        white_from_table(bad)


def test_white_calibration_files_round_trip(tmp_path):
    toml = tmp_path / "brf.toml"
    toml.write_text('name = "SRS-99 #7"\ntheta_i_deg = [0, 0, 0, 30]\ntheta_o_deg = [0, 30, 60, 30]\n'
                    'brf = [0.98, 0.985, 1.01, 0.99]\n')
    table = white_from_table(toml)
    f = save_white(table, tmp_path / "cal")
    back = load_white(f.path)
    assert back.name == "SRS-99 #7" and back.id == f.id and back(15.0, 30.0) == pytest.approx(table(15.0, 30.0))
    c = load_white(save_white(WhiteReference("plain", 0.97), tmp_path / "cal").path)
    assert c.reflectance == 0.97
    f.path.write_text(f.path.read_text().replace("0.985", "0.995"))
    with pytest.raises(ConfigError, match="does not match the id"):
        load_white(f.path)
