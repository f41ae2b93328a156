"""Protocol 2.0 framing of the emulator: CRC, stuffing, parsing (no I/O)."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from simulator.emulators import dynamixel_protocol as p

# ROBOTIS e-manual, Protocol 2.0 (also in docs/hardware.md).
VECTORS = {
    "ping": "FF FF FD 00 01 03 00 01 19 4E",
    "ping reply": "FF FF FD 00 01 07 00 55 00 06 04 26 65 5D",
    "read position": "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",
    "read reply": "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0",
    "write goal": "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
    "status": "FF FF FD 00 01 04 00 55 00 A1 0C",
    "sync read": "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA",
    "sync write": "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87",
    "clear": "FF FF FD 00 01 08 00 10 01 44 58 4C 22 B1 DC",
}


@pytest.mark.parametrize("name", VECTORS)
def test_build_packet_reproduces_the_manual(name):
    raw = bytes.fromhex(VECTORS[name])
    assert p.crc16(raw[:-2]) == int.from_bytes(raw[-2:], "little")
    assert p.build_packet(raw[4], raw[7], raw[8:-2]) == raw


def test_crc_matches_the_bitwise_definition_of_hardware_md():
    def bitwise(data):
        crc = 0
        for b in data:
            crc ^= b << 8
            for _ in range(8):
                crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        return crc
    data = bytes(range(256)) * 2
    assert p.crc16(data) == bitwise(data)


def test_stuffing_inserts_fd_after_every_ff_ff_fd():
    assert p.stuff(b"\x55\xff\xff\xfd\x01") == b"\x55\xff\xff\xfd\xfd\x01"
    assert p.stuff(b"\xff\xff\xfd\xff\xff\xfd") == b"\xff\xff\xfd\xfd\xff\xff\xfd\xfd"
    assert p.destuff(b"\x55\xff\xff\xfd\xfd\x01") == b"\x55\xff\xff\xfd\x01"
    assert p.destuff(b"\x55\xff\xff\xfd\x01") == b"\x55\xff\xff\xfd\x01"  # unstuffed stays


@given(st.binary(max_size=40))
def test_destuff_inverts_stuff(body):
    assert p.destuff(p.stuff(body)) == body


def test_stuffed_packet_counts_stuffed_length():
    raw = p.build_status(3, 0, b"\xff\xff\xfd\x00")
    assert int.from_bytes(raw[5:7], "little") == len(raw) - 7
    assert b"\xff\xff\xfd\xfd" in raw[7:]
    packet = p.PacketParser().feed(raw)[0]
    assert packet.params == b"\x00\xff\xff\xfd\x00"


def test_parser_accepts_unstuffed_header_bytes_in_params_as_the_sdk_sends_them():
    raw = p.build_packet(1, p.WRITE, b"\x74\x00\xff\xff\xfd\xff", stuffing=False)
    packets = p.PacketParser().feed(raw)
    assert [(k.id, k.instruction, k.params) for k in packets] == [(1, p.WRITE, b"\x74\x00\xff\xff\xfd\xff")]


def test_parser_reassembles_chunks_skips_garbage_and_drops_bad_crc():
    good = bytes.fromhex(VECTORS["ping"])
    bad = bytearray(bytes.fromhex(VECTORS["read position"]))
    bad[-1] ^= 0x01
    parser = p.PacketParser()
    stream = b"\x00\xff\x13" + bytes(bad) + good + good
    got = []
    for i in range(0, len(stream), 3):
        got += parser.feed(stream[i:i + 3])
    assert [k.raw for k in got] == [good, good]
    assert parser.crc_errors == 1
    assert parser.pending == 0


def test_parser_rejects_absurd_length_as_a_false_header():
    parser = p.PacketParser()
    packets = parser.feed(b"\xff\xff\xfd\x00\x01\xff\xff" + bytes.fromhex(VECTORS["ping"]))
    assert [k.instruction for k in packets] == [p.PING]
