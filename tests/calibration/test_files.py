"""Calibration files: ids that name the content, atomic writes, strict reading."""

import tomllib
from datetime import datetime, timezone

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from calibration.files import ConfigError, calibrations_folder, dumps_toml, make_id, read_calibration, write_calibration

WHEN = datetime(2026, 7, 14, 10, 15, 0, tzinfo=timezone.utc)
BODY = {"fx": 610.25, "width": 640, "ok": True, "name": 'a "quoted" name', "distortion": [-0.08, 0.02, 0.0],
        "rotation": [[1.0, 0.0], [0.0, 1.0]], "std": {"fx": 0.5}, "views": [{"name": "v0", "error_px": 0.1},
                                                                              {"name": "v1", "error_px": 0.2}]}


def test_the_id_is_kind_utc_time_and_content_hash():
    cal_id, created = make_id("camera", BODY, WHEN)
    assert cal_id.startswith("camera-20260714T101500Z-") and len(cal_id.split("-")[-1]) == 8
    assert created == "2026-07-14T10:15:00Z"
    other, _ = make_id("camera", {**BODY, "fx": 610.26}, WHEN)
    assert other != cal_id  # another content, another id
    assert make_id("camera", dict(BODY), WHEN)[0] == cal_id


def test_written_into_the_calibrations_folder_and_read_back(tmp_path):
    folder = calibrations_folder(tmp_path)
    f = write_calibration("camera", BODY, folder, when=WHEN)
    assert f.path == folder / f"{f.id}.toml" and f.path.exists()
    assert not list(folder.glob(".*.tmp"))  # the temporary file was renamed into place
    back = read_calibration(f.path, "camera")
    assert back.id == f.id and back.created_utc == "2026-07-14T10:15:00Z"
    assert dict(back.body) == BODY


def test_an_explicit_file_name_is_used_as_given(tmp_path):
    f = write_calibration("pose", BODY, tmp_path / "sub" / "POSE.toml", when=WHEN)
    assert f.path == tmp_path / "sub" / "POSE.toml"
    assert read_calibration(f.path).kind == "pose"


def test_an_edited_file_is_refused(tmp_path):
    f = write_calibration("camera", BODY, tmp_path / "cam.toml", when=WHEN)
    f.path.write_text(f.path.read_text().replace("fx = 610.25", "fx = 611.0"))
    with pytest.raises(ConfigError, match=r"cam\.toml: camera: the table does not match the id .*edited"):
        read_calibration(f.path)


def test_the_wrong_kind_missing_header_and_bad_id_are_named(tmp_path):
    f = write_calibration("camera", BODY, tmp_path / "cam.toml", when=WHEN)
    with pytest.raises(ConfigError, match=r"cam\.toml: calibration\.kind: expected a 'pose' calibration, got 'camera'"):
        read_calibration(f.path, "pose")
    bare = tmp_path / "bare.toml"
    bare.write_text("[camera]\nfx = 1.0\n")
    with pytest.raises(ConfigError, match=r"bare\.toml: calibration: is required"):
        read_calibration(bare)
    bad = tmp_path / "bad.toml"
    bad.write_text(f.path.read_text().replace(f.id, "camera-today-abc"))
    with pytest.raises(ConfigError, match=r"calibration\.id: expected 'camera-YYYYmmddTHHMMSSZ-xxxxxxxx'"):
        read_calibration(bad)
    extra = tmp_path / "extra.toml"
    extra.write_text(f.path.read_text() + "\n[other]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"other: unknown key"):
        read_calibration(extra)


def test_non_finite_and_unknown_values_are_refused():
    with pytest.raises(ValueError, match=r"a\.b = nan: expected a finite number"):
        dumps_toml({"a": {"b": float("nan")}})
    with pytest.raises(TypeError, match="cannot be written"):
        dumps_toml({"a": object()})


def test_numpy_scalars_are_written_as_plain_numbers():
    text = dumps_toml({"x": np.float64(0.1), "n": np.int64(3), "b": np.bool_(True)})
    assert tomllib.loads(text) == {"x": 0.1, "n": 3, "b": True}
    assert "np." not in text


values = st.recursive(
    st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-2**63, 2**63 - 1), st.booleans(),
              st.text(max_size=8)),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(min_size=1, max_size=6), inner, min_size=1, max_size=3),
    max_leaves=8)


@given(st.dictionaries(st.text(min_size=1, max_size=6), values, max_size=4))
def test_the_writer_round_trips_through_tomllib(doc):
    # lists mixing tables with other values are not TOML; keep the property to what we write
    def valid(v):
        if isinstance(v, list):
            kinds = {isinstance(x, dict) for x in v}
            return len(kinds) <= 1 and all(valid(x) for x in v)
        if isinstance(v, dict):
            return all(valid(x) for x in v.values())
        return True

    if not valid(doc):
        return
    text = dumps_toml(doc)
    assert tomllib.loads(text) == doc
    assert dumps_toml(tomllib.loads(text)) == text  # canonical: the hash is stable on re-reading
