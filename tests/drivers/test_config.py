"""Strict TOML configuration (drivers/config.py): every error names the file, the key and what was
expected, and a key nobody reads is an error; on real files."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from drivers.config import ConfigError, Table, did_you_mean, load_toml, loads_toml, read_config_text, unknown_key_error


def error_text(call) -> str:
    with pytest.raises(ConfigError) as info:
        call()
    return str(info.value)


# -- reading the file ------------------------------------------------------------------------------
def test_a_byte_order_mark_is_dropped_and_the_rest_is_the_text(tmp_path: Path):
    path = tmp_path / "rig.toml"
    path.write_bytes("\ufeffname = \"bänk\"\n".encode("utf-8"))
    assert read_config_text(path) == 'name = "bänk"\n'
    assert load_toml(path) == {"name": "bänk"}  # tomllib itself refuses a BOM


def test_missing_folder_and_non_utf8_files_name_the_file_and_the_reason(tmp_path: Path):
    assert error_text(lambda: read_config_text(tmp_path / "none.toml")) == f"{tmp_path / 'none.toml'}: file not found"
    assert error_text(lambda: load_toml(tmp_path)) == f"{tmp_path}: cannot be read: a folder, not a file"
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "b\xe4nk"\n')
    assert error_text(lambda: read_config_text(latin)) == (
        f"{latin}: cannot be read: not UTF-8 text (byte 9: invalid continuation byte)")


def test_malformed_toml_names_the_file_and_where_toml_stopped(tmp_path: Path):
    path = tmp_path / "bad.toml"
    path.write_text("[axes\nx = 1\n")
    message = error_text(lambda: load_toml(path))
    assert message.startswith(f"{path}: is not valid TOML: ") and "line 1" in message
    with pytest.raises(ConfigError) as info:
        loads_toml("a = ", "inline.toml")
    assert (info.value.path, info.value.key) == ("inline.toml", "")
    assert isinstance(info.value, ValueError)  # the CLI's exit 2, one line


# -- unknown keys --------------------------------------------------------------------------------------
def test_an_unknown_key_is_named_with_its_table_the_nearest_allowed_key_and_all_of_them():
    e = unknown_key_error("c.toml", "design", "budget_hours", ["kind", "budget_h"])
    assert (e.path, e.key) == ("c.toml", "design.budget_hours")
    assert str(e) == ("c.toml: design.budget_hours: unknown key in [design]; did you mean budget_h? "
                      "(allowed: budget_h, kind)")
    top = unknown_key_error("c.toml", "", "zzz", [])
    assert str(top) == "c.toml: zzz: unknown key in the top level (allowed: none)"


def test_did_you_mean_only_for_a_close_enough_name():
    assert did_you_mean("max_deg", ["min_deg", "max_deg_s", "name"]) == "; did you mean max_deg_s?"
    assert did_you_mean("port", ["gear_ratio", "zero_offset_deg"]) == ""
    assert did_you_mean("x", []) == ""


# -- Table.get ------------------------------------------------------------------------------------------
def table(text: str, where: str = "axes.z", **kw) -> Table:
    return Table(loads_toml(text, "rig.toml"), "rig.toml", where, **kw)


def test_values_of_the_asked_kind_and_defaults():
    t = table('a = 3\nb = 2.5\nc = "x"\nd = true\ne = [1, 2]\nf = {g = 1}\n')
    got = (t.get("a", float), t.get("a", int), t.get("b", float), t.get("c", str), t.get("d", bool),
           t.get("e", list), t.get("f", dict), t.get("missing", float, 7.0))
    assert got == (3.0, 3, 2.5, "x", True, [1, 2], {"g": 1}, 7.0)
    assert type(got[0]) is float and type(got[1]) is int  # an integer where a number is asked becomes one
    t.finish()  # every key was read


@pytest.mark.parametrize("text, kind, message", [
    ("", float, "rig.toml: axes.z.k: is required (a number)"),
    ("", str, "rig.toml: axes.z.k: is required (a string)"),
    ("k = true", int, "rig.toml: axes.z.k: expected an integer, got boolean True"),  # a bool is no number
    ("k = true", float, "rig.toml: axes.z.k: expected a number, got boolean True"),
    ("k = 1", bool, "rig.toml: axes.z.k: expected true or false, got integer 1"),
    ("k = 1.5", int, "rig.toml: axes.z.k: expected an integer, got float 1.5"),
    ('k = "3"', float, "rig.toml: axes.z.k: expected a number, got string '3'"),
    ("k = [1]", dict, "rig.toml: axes.z.k: expected a table, got array [1]"),
    ("k = inf", float, "rig.toml: axes.z.k: expected a finite number, got inf"),
    ("k = nan", float, "rig.toml: axes.z.k: expected a finite number, got nan"),
])
def test_a_wrong_or_missing_value_names_file_key_kind_and_value(text, kind, message):
    with pytest.raises(ConfigError, match="^" + re.escape(message) + "$") as info:
        table(text).get("k", kind)
    assert info.value.key == "axes.z.k"


def test_choices_and_checks_name_what_is_allowed_and_what_was_given():
    t = table('mode = "fast"\nrate = -2.0\nn = 4\n')
    assert error_text(lambda: t.get("mode", str, choices=("folder", "gphoto2"))) == (
        "rig.toml: axes.z.mode: expected one of 'folder', 'gphoto2'; got 'fast'")
    positive = lambda v: None if v > 0 else "must be > 0"  # noqa: E731
    assert error_text(lambda: t.get("rate", float, check=positive)) == "rig.toml: axes.z.rate: must be > 0; got -2.0"
    assert t.get("n", int, check=positive, choices=(2, 4)) == 4


def test_a_key_nobody_read_is_refused_at_finish_naming_the_keys_that_were_read():
    t = table("min_deg = 1\nmax_dge = 2\n")
    t.get("min_deg", float)
    t.get("max_deg", float, 90.0)
    assert error_text(t.finish) == (
        "rig.toml: axes.z.max_dge: unknown key in [axes.z]; did you mean max_deg? (allowed: max_deg, min_deg)")


def test_declared_keys_refuse_an_unknown_key_at_once_and_a_parser_reading_another():
    message = error_text(lambda: table("spead = 1\n", keys=("speed", "name")))
    assert message == "rig.toml: axes.z.spead: unknown key in [axes.z]; did you mean speed? (allowed: name, speed)"
    t = table("speed = 1\n", keys=("speed", "name"))
    assert t.has("speed") and not t.has("name")
    with pytest.raises(AssertionError, match="key 'sped' of \\[axes.z\\] is asked for"):
        t.has("sped")


def test_sub_tables_carry_their_dotted_path_and_a_non_table_is_named():
    t = Table(loads_toml("[axes.z]\nmin_deg = 'low'\n[geometry]\n", "rig.toml"), "rig.toml")
    axes = t.table("axes")
    z = axes.table("z", keys=("min_deg",))
    assert z.where == "axes.z" and z.key("min_deg") == "axes.z.min_deg"
    assert error_text(lambda: z.get("min_deg", float)) == "rig.toml: axes.z.min_deg: expected a number, got string 'low'"
    assert t.table("camera", None) is None
    assert error_text(lambda: t.table("light")) == "rig.toml: light: is required (a table)"
    assert error_text(lambda: Table(3, "rig.toml", "axes.z")) == "rig.toml: axes.z: must be a table, got integer 3"
    raw = t.take_raw("geometry")
    assert raw == {}
    t.finish()  # axes, camera, light and geometry were all asked for

