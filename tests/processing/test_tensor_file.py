"""Mitsuba's tensor file format (processing.tensor_file): a round trip of every dtype, the bytes
against the layout Mitsuba's TensorFile reads, and every malformed file named."""

import struct

import numpy as np
import pytest

from processing.tensor_file import DTYPE_CODES, MAGIC, TensorFileError, read_tensor_file, write_tensor_file


def test_tensor_file_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    fields = {
        "text": "façade ∂",
        "bytes": np.arange(5, dtype=np.uint8),
        "i16": rng.integers(-1000, 1000, (3, 4)).astype(np.int16),
        "f32": rng.normal(size=(2, 3, 5)).astype(np.float32),
        "f64": rng.normal(size=(7,)),
        "u64": np.array([2**63 + 5], dtype=np.uint64),
        "scalar": np.array(1.5, dtype=np.float32),
        "big_endian": np.arange(6, dtype=">i4").reshape(2, 3),
    }
    path = write_tensor_file(tmp_path / "t.tensor", fields)
    back = read_tensor_file(path)
    assert list(back) == list(fields)
    assert bytes(back["text"]).decode() == fields["text"]
    for name in list(fields)[1:]:
        np.testing.assert_array_equal(back[name], fields[name])
        assert back[name].dtype == np.dtype(fields[name].dtype).newbyteorder("<")
    assert list(tmp_path.iterdir()) == [path]  # written through a temporary file, nothing left over


def test_the_bytes_are_the_layout_mitsuba_reads(tmp_path):
    # Written out by hand from the format (module notes): header, one field entry, the data at
    # the next multiple of 8.
    data = np.array([1.5, -2.0], dtype="<f4")
    entry = struct.pack("<H", 2) + b"ab" + struct.pack("<HB", 1, 10)
    header_len = len(MAGIC) + 2 + 4 + len(entry) + 8 + 8  # ... + offset + one dimension
    offset = -(-header_len // 8) * 8
    expected = (MAGIC + bytes([1, 0]) + struct.pack("<I", 1) + entry + struct.pack("<QQ", offset, 2)
                + b"\0" * (offset - header_len) + data.tobytes())
    path = write_tensor_file(tmp_path / "t.tensor", {"ab": data})
    assert path.read_bytes() == expected
    assert DTYPE_CODES[np.dtype("<f4")] == 10


def test_no_fields_is_a_valid_file(tmp_path):
    path = write_tensor_file(tmp_path / "empty.tensor", {})
    assert path.read_bytes() == MAGIC + bytes([1, 0]) + struct.pack("<I", 0)
    assert read_tensor_file(path) == {}


def _spoiled(tmp_path, name, edit):
    good = write_tensor_file(tmp_path / "good.tensor", {"ab": np.arange(4, dtype="<f8")}).read_bytes()
    path = tmp_path / name
    path.write_bytes(edit(bytearray(good)))
    return path


@pytest.mark.parametrize("name, edit, match", [
    ("magic.tensor", lambda b: b"TENSOR_FILE\0" + b[12:], r"magic\.tensor: not a tensor file"),
    ("short.tensor", lambda b: b[:10], r"short\.tensor: not a tensor file"),
    ("version.tensor", lambda b: b[:12] + bytes([2, 0]) + b[14:], r"version\.tensor: tensor file version 2\.0; expected 1\.0"),
    ("table.tensor", lambda b: b[:25], r"table\.tensor: the field table is truncated \(field 1 of 1\)"),
    # a table claiming fields that are not there reads the padding and the data as entries
    ("count.tensor", lambda b: b[:14] + struct.pack("<I", 3) + b[18:], r"count\.tensor: (the field table|field 'ab' \(#1\))"),
    ("dtype.tensor", lambda b: b[:24] + bytes([12]) + b[25:], r"dtype\.tensor: field 'ab' has unknown dtype code 12"),
    ("data.tensor", lambda b: b[:-1], r"data\.tensor: field 'ab' \(#1\) lies outside the file \(bytes 48\.\.80 of 79\)"),
])
def test_a_malformed_file_is_named_with_what_is_wrong(tmp_path, name, edit, match):
    path = _spoiled(tmp_path, name, edit)
    with pytest.raises(TensorFileError, match=match) as err:
        read_tensor_file(path)
    assert isinstance(err.value, ValueError) and "\n" not in str(err.value)


@pytest.mark.parametrize("fields, match", [
    ({"z": np.zeros(2, complex)}, r"field 'z' has dtype complex128; expected one of"),
    ({"ok": np.zeros(2), "": np.zeros(2)}, "a field name must be 1 to 65535 bytes, got ''"),
    ({"o": np.array(["x"], dtype=object)}, r"field 'o' has dtype object"),
])
def test_what_cannot_be_written_is_named_and_nothing_is_written(tmp_path, fields, match):
    with pytest.raises(ValueError, match=rf"write_tensor_file {tmp_path / 'bad.tensor'}: {match}"):
        write_tensor_file(tmp_path / "bad.tensor", fields)
    assert list(tmp_path.iterdir()) == []
