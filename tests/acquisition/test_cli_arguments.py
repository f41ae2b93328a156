"""acquisition.cli.arguments: each argparse type turns a flag's text into its value or refuses
it with what was expected and what was given, and gonio prints that as one line naming the
flag, exit code 2."""

from __future__ import annotations

import argparse

import pytest

from acquisition.cli import GonioParser
from acquisition.cli.arguments import integer, new_file, number, number_list, positive, tcp_port


def refused(parse, text: str) -> str:
    with pytest.raises(argparse.ArgumentTypeError) as e:
        parse(text)
    return str(e.value)


def test_integers_in_their_range():
    assert integer(1)("7") == 7 and integer(0, 65535)("0") == 0 and integer()("-12") == -12
    assert integer(None, 3)("3") == 3
    assert refused(integer(1), "0") == "expected an integer >= 1, got 0"
    assert refused(integer(None, 3), "4") == "expected an integer <= 3, got 4"
    assert refused(integer(2, 5), "6") == "expected an integer in [2, 5], got 6"
    assert refused(integer(1), "2.5") == "expected an integer >= 1, got '2.5'"
    assert refused(integer(), "x") == "expected an integer, got 'x'"


def test_numbers_with_open_and_closed_ends_and_units():
    assert number(0, 90, high_open=True)("0") == 0.0 and number(0, 90, high_open=True)("89.5") == 89.5
    assert refused(number(0, 90, high_open=True, unit="deg"), "90") == "expected a number in [0, 90) deg, got 90"
    assert refused(number(1, low_open=True), "1") == "expected a number > 1, got 1"
    assert refused(number(None, 2, high_open=True), "2") == "expected a number < 2, got 2"
    assert refused(number(unit="deg"), "north") == "expected a finite number (deg), got 'north'"
    for text in ("nan", "inf", "-inf"):  # float() takes them; a flag does not
        assert refused(number(), text) == f"expected a finite number, got {text}"
    assert refused(number(0, 1), "nan") == "expected a number in [0, 1], got nan"


def test_positive_is_above_zero():
    assert positive("s")("0.001") == 0.001
    assert refused(positive("s"), "0") == "expected a number > 0 s, got 0"
    assert refused(positive(), "-1") == "expected a number > 0, got -1"


def test_number_lists_are_each_in_range_and_say_the_example():
    parse = number_list(5, 90, high_open=True, unit="deg", example="20,40")
    assert parse("20,40") == (20.0, 40.0) and parse(" 5 , 89.9") == (5.0, 89.9)
    expected = "expected numbers in [5, 90) deg separated by commas, e.g. 20,40"
    for text in ("95", "a,b", "20,,40", "", "20;40"):
        assert refused(parse, text) == f"{expected}, got {text!r}"
    assert refused(number_list(), "x") == "expected numbers separated by commas, got 'x'"


def test_ports_from_zero_to_65535():
    assert tcp_port("0") == 0 and tcp_port("65535") == 65535
    assert refused(tcp_port, "70000") == "expected an integer in [0, 65535], got 70000"


def test_a_new_file_needs_its_folder_and_is_no_folder(tmp_path):
    assert new_file(str(tmp_path / "out.csv")) == tmp_path / "out.csv"
    assert refused(new_file, str(tmp_path)) == f"{tmp_path} is a folder; give a file name in it, e.g. {tmp_path / 'out'}"
    assert refused(new_file, str(tmp_path / "no" / "out.csv")) == f"folder {tmp_path / 'no'} does not exist"


def test_the_types_name_themselves_in_argparse_messages():
    assert {f.__name__ for f in (integer(), number(), positive(), number_list())} == {"integer", "number", "numbers"}


def test_gonio_prints_a_refusal_as_one_line_naming_the_flag(capsys):
    parser = GonioParser(prog="gonio process")
    parser.add_argument("--resolution", type=integer(1))
    with pytest.raises(SystemExit) as e:
        parser.parse_args(["--resolution", "0"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err == "gonio process: --resolution: expected an integer >= 1, got 0 (see gonio process --help)\n"
