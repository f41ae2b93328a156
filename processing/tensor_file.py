"""Mitsuba's tensor file format (``.bsdf`` files of the RGL material database, and others).

Layout, little-endian, as Mitsuba 3's ``TensorFile`` (src/core/tensor.cpp) reads it:

- the 12 bytes ``tensor_file\\0``, then the version as two uint8 (1, 0), then the number of
  fields as uint32;
- per field: its name's length (uint16) and the name (UTF-8), the number of dimensions
  (uint16), the dtype code (uint8; :data:`DTYPE_CODES`), the byte offset of its data from
  the start of the file (uint64), then one uint64 per dimension (the shape, C order);
- the fields' data, each at its offset (we align them to 8 bytes, as Mitsuba's own
  ``tensor_io.write`` does).

The dtype codes are Mitsuba's ``Struct::Type`` numbers: 1 uint8, 2 int8, 3 uint16,
4 int16, 5 uint32, 6 int32, 7 uint64, 8 int64, 9 float16, 10 float32, 11 float64.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from .files import atomic_path

__all__ = ["read_tensor_file", "write_tensor_file", "TensorFileError", "DTYPE_CODES"]

MAGIC = b"tensor_file\0"
VERSION = (1, 0)
#: numpy dtype -> Mitsuba's Struct::Type code.
DTYPE_CODES: dict[np.dtype, int] = {
    np.dtype("u1"): 1, np.dtype("i1"): 2, np.dtype("<u2"): 3, np.dtype("<i2"): 4,
    np.dtype("<u4"): 5, np.dtype("<i4"): 6, np.dtype("<u8"): 7, np.dtype("<i8"): 8,
    np.dtype("<f2"): 9, np.dtype("<f4"): 10, np.dtype("<f8"): 11,
}
_DTYPES: dict[int, np.dtype] = {code: dtype for dtype, code in DTYPE_CODES.items()}
_ALIGN = 8


class TensorFileError(ValueError):
    """A file that is not a well-formed tensor file (the message names the file and field)."""


def write_tensor_file(path: str | os.PathLike[str], fields: dict[str, np.ndarray]) -> Path:
    """Write ``fields`` (name -> array; a ``str`` is written as its UTF-8 bytes, uint8) as a
    tensor file, atomically (:func:`processing.files.atomic_path`). Fields keep their order.
    Arrays are stored little-endian in one of the dtypes of :data:`DTYPE_CODES`."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {}
    for name, value in fields.items():
        if isinstance(value, str):
            value = np.frombuffer(value.encode("utf-8"), dtype=np.uint8)
        arr = np.ascontiguousarray(value)
        dtype = arr.dtype.newbyteorder("<") if arr.dtype.byteorder == ">" else arr.dtype
        if dtype not in DTYPE_CODES:
            raise ValueError(f"write_tensor_file {path}: field {name!r} has dtype {arr.dtype}; "
                             f"expected one of {', '.join(str(d) for d in DTYPE_CODES)}")
        if not name or len(name.encode("utf-8")) > 0xFFFF:
            raise ValueError(f"write_tensor_file {path}: a field name must be 1 to 65535 bytes, got {name!r}")
        arrays[name] = arr.astype(dtype, copy=False)
    header = bytearray(MAGIC + bytes(VERSION) + struct.pack("<I", len(arrays)))
    offset_slots = {}
    for name, arr in arrays.items():
        label = name.encode("utf-8")
        header += struct.pack("<H", len(label)) + label + struct.pack("<HB", arr.ndim, DTYPE_CODES[arr.dtype])
        offset_slots[name] = len(header)
        header += struct.pack("<Q", 0) + struct.pack(f"<{arr.ndim}Q", *arr.shape)
    position = len(header)
    offsets = {}
    for name, arr in arrays.items():
        position = -(-position // _ALIGN) * _ALIGN
        offsets[name] = position
        position += arr.nbytes
    for name, slot in offset_slots.items():
        header[slot:slot + 8] = struct.pack("<Q", offsets[name])
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(header)
        for name, arr in arrays.items():
            fh.write(b"\0" * (offsets[name] - fh.tell()))
            fh.write(arr.tobytes())
    return path


def read_tensor_file(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Every field of a tensor file, name -> array (in file order; copies, not views).

    Raises :class:`TensorFileError` (a ``ValueError``) naming the file — and the field —
    for a file that is not a tensor file: wrong magic or version, a truncated field table,
    an unknown dtype code, data beyond the end of the file.
    """
    path = Path(path)
    data = path.read_bytes()
    if len(data) < len(MAGIC) + 6 or data[:len(MAGIC)] != MAGIC:
        raise TensorFileError(f"{path}: not a tensor file (it does not start with 'tensor_file\\0')")
    version = tuple(data[12:14])
    if version != VERSION:
        raise TensorFileError(f"{path}: tensor file version {version[0]}.{version[1]}; expected 1.0")
    (n_fields,) = struct.unpack_from("<I", data, 14)
    pos = 18
    table = []
    try:
        for k in range(n_fields):
            (n,) = struct.unpack_from("<H", data, pos)
            name_bytes = data[pos + 2:pos + 2 + n]
            if len(name_bytes) != n:
                raise struct.error("name cut short")
            name = name_bytes.decode("utf-8", errors="replace")
            pos += 2 + n
            ndim, code, offset = struct.unpack_from("<HBQ", data, pos)
            pos += 11
            shape = struct.unpack_from(f"<{ndim}Q", data, pos)
            pos += 8 * ndim
            table.append((k, name, code, offset, shape))
    except struct.error:
        raise TensorFileError(f"{path}: the field table is truncated (field {len(table) + 1} of {n_fields})") from None
    fields = {}
    for k, name, code, offset, shape in table:
        if code not in _DTYPES:
            raise TensorFileError(f"{path}: field {name!r} has unknown dtype code {code}")
        dtype = _DTYPES[code]
        count = int(np.prod(shape, dtype=np.uint64)) if shape else 1
        end = offset + count * dtype.itemsize
        if offset < pos or end > len(data):
            raise TensorFileError(f"{path}: field {name!r} (#{k + 1}) lies outside the file "
                                  f"(bytes {offset}..{end} of {len(data)})")
        fields[name] = np.frombuffer(data, dtype=dtype, count=count, offset=offset).reshape(shape).copy()
    return fields
