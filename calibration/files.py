"""Calibration files: one TOML file per calibration, named by an id that the journal records.

```toml
[calibration]
id = "camera-20260714T101500Z-3f9a1c2b"   # kind - UTC time written - first 8 hex of SHA-256
kind = "camera"
created_utc = "2026-07-14T10:15:00Z"
format = 1

[camera]                                   # the body: one table named after the kind
fx = 610.2
...
```

The hash is over the body's canonical TOML text (as :func:`dumps_toml` writes it), so the
id names the content: :func:`read_calibration` refuses a file whose body no longer matches
its id (an edited calibration would silently change what old journal rows refer to).
Files are stored beside the campaigns, in a ``calibrations/`` folder
(:func:`calibrations_folder`), as ``<id>.toml``; written atomically (temporary file, fsync,
rename), so a crash never leaves half a calibration.
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

from drivers.config import ConfigError, Table, load_toml
from processing.files import write_bytes_atomically

log = logging.getLogger(__name__)

FORMAT = 1
_ID = re.compile(r"^(?P<kind>[a-z][a-z0-9_]*)-(?P<time>\d{8}T\d{6}Z)-(?P<hash>[0-9a-f]{8})$")
_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


class CalibrationError(ValueError):
    """A calibration cannot be made from the data given (too few views, no board, no peak, a
    degenerate geometry, …). The message names the input and what was expected."""


@dataclass(frozen=True)
class CalibrationFile:
    """A calibration as stored: its id, kind, creation time and body (the kind's table)."""

    id: str
    kind: str
    created_utc: str
    body: Mapping[str, Any]
    path: Path | None = None


def calibrations_folder(root: str | Path) -> Path:
    """The folder beside the campaigns (under ``root``) that holds calibration files."""
    return Path(root) / "calibrations"


def content_hash(body: Mapping[str, Any]) -> str:
    """First 8 hex digits of the SHA-256 of the body's canonical TOML text."""
    return hashlib.sha256(dumps_toml(body).encode("utf-8")).hexdigest()[:8]


def make_id(kind: str, body: Mapping[str, Any], when: datetime | None = None) -> tuple[str, str]:
    """(id, created_utc) for a body written at ``when`` (default: now, UTC)."""
    if not re.fullmatch(r"[a-z][a-z0-9_]*", kind):
        raise ValueError(f"calibration kind {kind!r}: expected lower-case letters, digits and _")
    when = (when or datetime.now(timezone.utc)).astimezone(timezone.utc)
    return f"{kind}-{when:%Y%m%dT%H%M%SZ}-{content_hash(body)}", f"{when:%Y-%m-%dT%H:%M:%SZ}"


def write_calibration(kind: str, body: Mapping[str, Any], out: str | Path | None = None, *,
                      when: datetime | None = None) -> CalibrationFile:
    """Write a calibration file atomically and return it (with its path).

    Parameters
    ----------
    kind : str
        E.g. ``"camera"``; the body is stored in the table of that name.
    body : mapping
        Plain TOML values (str, int, finite float, bool, lists, nested mappings).
    out : path, optional
        A file ending in ``.toml``, or a folder to hold ``<id>.toml`` (created if needed).
        Default: ``calibrations/`` in the working directory.
    when : datetime, optional
        Creation time (default now); part of the id.
    """
    cal_id, created = make_id(kind, body, when)
    out = Path("calibrations") if out is None else Path(out)
    path = out if out.suffix == ".toml" else out / f"{cal_id}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {"id": cal_id, "kind": kind, "created_utc": created, "format": FORMAT}
    text = (f"# gonio {kind} calibration. The id hashes the [{kind}] table: do not edit it by hand.\n"
            + dumps_toml({"calibration": header, kind: dict(body)}))
    write_text_atomically(path, text)
    log.info("wrote calibration %s to %s", cal_id, path)
    return CalibrationFile(cal_id, kind, created, dict(body), path)


def read_calibration(path: str | Path, kind: str | None = None) -> CalibrationFile:
    """Read a calibration file, checking its header, its kind and that the body matches the id.

    Raises
    ------
    drivers.config.ConfigError
        Naming the file and the key: missing header, wrong kind, an id that does not match.
    """
    data = load_toml(path)
    doc = Table(data, path)
    head = doc.table("calibration")
    cal_id = head.get("id", str)
    file_kind = head.get("kind", str)
    created = head.get("created_utc", str)
    head.get("format", int, check=lambda v: None if v == FORMAT else f"this gonio reads format {FORMAT}")
    head.finish()
    if kind is not None and file_kind != kind:
        raise ConfigError(path, "calibration.kind", f"expected a {kind!r} calibration, got {file_kind!r}")
    m = _ID.match(cal_id)
    if m is None or m["kind"] != file_kind:
        raise ConfigError(path, "calibration.id", f"expected '{file_kind}-YYYYmmddTHHMMSSZ-xxxxxxxx', got {cal_id!r}")
    body = doc.table(file_kind).data
    doc.finish()
    if content_hash(body) != m["hash"]:
        raise ConfigError(path, f"{file_kind}", f"the table does not match the id {cal_id!r} (hash "
                          f"{content_hash(body)}): the file was edited after it was written; recalibrate")
    return CalibrationFile(cal_id, file_kind, created, body, Path(path))


def read_csv_columns(path: str | Path, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> dict:
    """The numeric columns of a CSV file (a header line naming them; blank lines and ``#``
    comments skipped) as float arrays, by name; :class:`CalibrationError` naming the file,
    the line and the column for anything else (a missing or unknown column, a short row, a
    value that is not a number)."""
    import csv

    import numpy as np

    path = Path(path)
    try:
        lines = [ln for ln in path.read_text(encoding="utf-8").splitlines()
                 if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot be read ({exc.strerror})") from None
    rows = list(csv.reader(lines))
    header = [c.strip() for c in rows[0]] if rows else []
    unknown = [c for c in header if c not in required + optional]
    missing = [c for c in required if c not in header]
    if unknown or missing:
        raise CalibrationError(f"{path}: header {header}: expected the columns {', '.join(required)}"
                               + (f" (optional: {', '.join(optional)})" if optional else "")
                               + (f"; unknown {unknown[0]!r}" if unknown else ""))
    out: dict[str, list[float]] = {c: [] for c in header}
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise CalibrationError(f"{path}: data line {n}: {len(row)} values, expected {len(header)}")
        for c, v in zip(header, row):
            try:
                out[c].append(float(v))
            except ValueError:
                raise CalibrationError(f"{path}: data line {n}: {c} = {v.strip()!r} is not a number") from None
    return {c: np.array(v, dtype=float) for c, v in out.items()}


def write_text_atomically(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:mod:`processing.files`), creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomically(path, text.encode("utf-8"))


# -- a small TOML writer (tomllib only reads) ---------------------------------------------------
def dumps_toml(doc: Mapping[str, Any]) -> str:
    """Canonical TOML text of a mapping: keys in the given order, scalars before tables,
    lists of mappings as arrays of tables. Floats are written with ``repr`` (round-trips)."""
    lines: list[str] = []
    _table(doc, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_list(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(isinstance(x, Mapping) for x in v)


def _table(doc: Mapping[str, Any], where: list[str], lines: list[str]) -> None:
    for key, value in doc.items():
        if not (isinstance(value, Mapping) or _is_table_list(value)):
            lines.append(f"{_key(key)} = {_value(value, where + [key])}")
    for key, value in doc.items():
        if isinstance(value, Mapping):
            lines += ["", f"[{'.'.join(_key(k) for k in where + [key])}]"]
            _table(value, where + [key], lines)
        elif _is_table_list(value):
            for item in value:
                lines += ["", f"[[{'.'.join(_key(k) for k in where + [key])}]]"]
                _table(item, where + [key], lines)


def _key(key: str) -> str:
    if not isinstance(key, str):
        raise TypeError(f"TOML keys are strings, got {key!r}")
    return key if _BARE_KEY.match(key) else _string(key)


_ESCAPES = {"\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r", '"': '\\"', "\\": "\\\\"}


def _string(s: str) -> str:
    # TOML basic strings: the named escapes, and \uXXXX for every other control character
    out = "".join(_ESCAPES.get(ch) or (f"\\u{ord(ch):04x}" if ord(ch) < 0x20 or ord(ch) == 0x7F else ch) for ch in s)
    return f'"{out}"'


def _value(v: Any, where: list[str]) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"calibration value {'.'.join(where)} = {v!r}: expected a finite number")
        return repr(float(v))  # float(): numpy 2 scalars repr as "np.float64(…)"
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x, where) for x in v) + "]"
    if hasattr(v, "item") and hasattr(v, "dtype"):  # a numpy scalar
        return _value(v.item(), where)
    raise TypeError(f"calibration value {'.'.join(where)} = {v!r}: cannot be written to TOML")
