"""Control tables (drivers/dynamixel/control_table.py), cross-checked with the SDK's bundled .model files."""

from importlib import resources

import pytest

from drivers.dynamixel.control_table import (
    MODELS,
    MODELS_BY_NUMBER,
    XL430_W250,
    XM430_W350,
    decode_hardware_error,
    decode_status_error,
    model_name,
    model_table,
)

SDK_TABLES = resources.files("dynamixel_easy_sdk") / "control_table"


def sdk_model(filename):
    """{address: (size, name)} from a dynamixel_easy_sdk .model file's [control table] section."""
    lines = (SDK_TABLES / filename).read_text().splitlines()
    start = lines.index("[control table]") + 2  # skip the header row
    table = {}
    for line in lines[start:]:
        if not line.strip() or line.startswith("["):
            break
        address, size, name = line.split("\t")
        table.setdefault(int(address), (int(size), name))
    return table


@pytest.mark.parametrize("model, filename", [("XM430-W350", "xm430_w350.model"), ("XM430-W210", "xm430_w210.model"),
                                             ("XL430-W250", "xl430_w250.model")])
def test_tables_match_the_sdk_model_files(model, filename):
    ours = {item.address: (item.size, item.name) for item in model_table(model).items}
    sdk = {a: v for a, v in sdk_model(filename).items() if a < 168}  # indirect area not tabled
    assert ours == sdk


def test_model_numbers_match_the_sdk_index():
    index = dict(line.split("\t") for line in (SDK_TABLES / "dynamixel.model").read_text().splitlines()[1:] if line)
    for number, table in MODELS_BY_NUMBER.items():
        assert index[str(number)] == table.name.lower().replace("-", "_") + ".model"
        assert table["Model Number"].default == number
    assert XL430_W250.number == 1060 and XM430_W350.number == 1020


def test_xl430_has_load_where_the_xm430_has_current():
    assert "Present Load" in XL430_W250 and "Current Limit" not in XL430_W250
    assert "Present Current" in XM430_W350 and XM430_W350["Goal Current"].address == 102


def test_items_do_not_overlap_and_areas_follow_the_address():
    for table in MODELS.values():
        items = sorted(table.items, key=lambda i: i.address)
        for a, b in zip(items, items[1:]):
            assert a.address + a.size <= b.address, (table.name, a.name, b.name)
        assert all((i.area == "EEPROM") == (i.address < 64) for i in items)


def test_signed_decode_and_encode():
    item = XM430_W350["Present Position"]
    assert item.to_signed(0xFFFFFEAB) == -341 and item.to_signed(341) == 341
    assert item.to_bytes(-341) == b"\xab\xfe\xff\xff"
    assert XM430_W350["Moving"].to_signed(0xFF) == 255  # unsigned items stay unsigned
    assert XM430_W350.decode(122, bytes([1, 0x30]) + b"\x00" * 8 + (-5).to_bytes(4, "little", signed=True)) == {
        "Moving": 1, "Moving Status": 0x30, "Present PWM": 0, "Present Current": 0, "Present Velocity": 0,
        "Present Position": -5}


def test_decoders():
    assert decode_hardware_error(0b100100) == ("overheating", "overload")
    assert decode_hardware_error(0) == () and decode_hardware_error(0x42) == ("unknown bits 0x42",)
    assert decode_status_error(0x07) == "access error" and decode_status_error(0x80) == "hardware alert"
    assert decode_status_error(0x86) == "data limit error, hardware alert"
    assert model_name(1060) == "XL430-W250" and model_name(12) == "model 12"
    with pytest.raises(KeyError, match="known: XM430-W350"):
        model_table("MX-28")
