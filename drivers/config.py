"""Reading TOML configuration files strictly: every error names the file, the key and what
was expected, and unknown keys are errors (a typo must not silently become a default).

Used by the rig file (:mod:`drivers.rig`) and, above it, by the campaign file.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping


class ConfigError(ValueError):
    """A configuration file is unreadable or holds a bad value.

    ``path`` is the file, ``key`` the dotted key (``"axes.light_zenith.min_deg"``).
    """

    def __init__(self, path: str | Path, key: str, message: str) -> None:
        self.path, self.key = str(path), key
        where = f"{self.path}: {key}: " if key else f"{self.path}: "
        super().__init__(where + message)


def read_config_text(path: str | Path) -> str:
    """The text of a configuration file: UTF-8, a byte-order mark dropped (editors on Windows
    write one; TOML has no place for it). A missing, unreadable or non-UTF-8 file, or a
    folder, is a :class:`ConfigError`. Every TOML file gonio reads comes through here."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(path, "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(path, "", "cannot be read: a folder, not a file") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "", f"cannot be read: not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise ConfigError(path, "", f"cannot be read ({exc.strerror or exc})") from None
    return text.removeprefix("\ufeff")


def loads_toml(text: str, path: str | Path) -> dict[str, Any]:
    """Parse TOML text read from ``path``; malformed text is a :class:`ConfigError`."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "", f"is not valid TOML: {exc}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file (:func:`read_config_text`); a missing or malformed file is a :class:`ConfigError`."""
    return loads_toml(read_config_text(path), path)


def unknown_key_error(path: str | Path, where: str, key: str, allowed: Iterable[str]) -> ConfigError:
    """The error for ``key``, which table ``where`` (``""``: the top level) does not have:
    naming the key and the table, with the allowed key it most resembles (a typo such as
    ``budget_hours`` for ``budget_h``) and the allowed keys."""
    allowed = sorted(allowed)
    table = f"[{where}]" if where else "the top level"
    return ConfigError(path, f"{where}.{key}" if where else key,
                       f"unknown key in {table}{did_you_mean(key, allowed)} (allowed: {', '.join(allowed) or 'none'})")


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``"; did you mean X?"`` for the choice ``name`` most resembles (difflib), else ``""``."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]}?" if close else ""


REQUIRED = object()

_KIND_NAMES = {str: "a string", int: "an integer", float: "a number", bool: "true or false",
               list: "an array", dict: "a table"}


class Table:
    """One table of a parsed TOML document, read key by key.

    ``get`` ticks keys off as they are read; :meth:`finish` then rejects any key that nobody
    asked for, naming it and the keys that are allowed. A table made with ``keys`` (every key
    it may have) rejects an unknown key at once, before any ``get``: a misspelt key is then
    said to be unknown, not its intended key to be missing (``budget_hours`` for
    ``budget_h``), and reading a key outside ``keys`` is a programming error.
    """

    def __init__(self, data: Mapping[str, Any], path: str | Path, where: str = "",
                 keys: Iterable[str] | None = None) -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(path, where, f"must be a table, got {_describe(data)}")
        self.data, self.path, self.where = data, path, where
        self._taken: set[str] = set()
        self.keys = None if keys is None else frozenset(keys)
        if self.keys is not None:
            unknown = sorted(set(data) - self.keys)
            if unknown:
                raise unknown_key_error(path, where, unknown[0], self.keys)

    def _take(self, name: str) -> None:
        if self.keys is not None and name not in self.keys:
            raise AssertionError(f"key {name!r} of [{self.where}] is read but not among the table's declared keys")
        self._taken.add(name)

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def error(self, name: str, message: str) -> ConfigError:
        return ConfigError(self.path, self.key(name), message)

    def has(self, name: str) -> bool:
        if self.keys is not None and name not in self.keys:
            raise AssertionError(f"key {name!r} of [{self.where}] is asked for but not among the table's declared keys")
        return name in self.data

    def get(self, name: str, kind: type, default: Any = REQUIRED, *, choices: Iterable[Any] | None = None,
            check: Callable[[Any], str | None] | None = None) -> Any:
        """The value of ``name``, checked to be of ``kind`` (float accepts integers).

        ``choices`` restricts the value; ``check(value)`` returns an error text or None.
        """
        self._take(name)
        if name not in self.data:
            if default is REQUIRED:
                raise self.error(name, f"is required ({_KIND_NAMES.get(kind, kind.__name__)})")
            return default
        value = self.data[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
        if not ok:
            raise self.error(name, f"expected {_KIND_NAMES.get(kind, kind.__name__)}, got {_describe(value)}")
        if kind is float and not math.isfinite(value):
            raise self.error(name, f"expected a finite number, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"expected one of {', '.join(map(repr, choices))}; got {value!r}")
        if check is not None:
            problem = check(value)
            if problem:
                raise self.error(name, f"{problem}; got {value!r}")
        return value

    def table(self, name: str, default: Any = REQUIRED, *, keys: Iterable[str] | None = None) -> "Table | Any":
        """The sub-table ``name`` (``keys``: every key it may have, as for :class:`Table`)."""
        self._take(name)
        if name not in self.data:
            if default is REQUIRED:
                raise self.error(name, "is required (a table)")
            return default
        return Table(self.data[name], self.path, self.key(name), keys)

    def take_raw(self, name: str) -> Any:
        """The raw value (checked by the caller); marks the key as known."""
        self._take(name)
        return self.data[name]

    def finish(self) -> None:
        """Reject the first key nobody asked for (the keys asked for are the allowed ones)."""
        unknown = sorted(set(self.data) - self._taken)
        if unknown:
            raise unknown_key_error(self.path, self.where, unknown[0], self._taken)


_TOML_TYPES = ((bool, "boolean"), (int, "integer"), (float, "float"), (str, "string"),
               (list, "array"), (dict, "table"))


def _describe(value: Any) -> str:
    kind = next((name for t, name in _TOML_TYPES if isinstance(value, t)), type(value).__name__)
    return f"{kind} {value!r}"
