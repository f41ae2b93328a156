"""Dynamixel Protocol 2.0 framing for the emulator: CRC, byte stuffing, packet parsing.

Kept apart from any I/O (after pyserial's split of framing and transport). The drivers do
not use this module: they speak through the ROBOTIS SDK, so the emulator's framing is an
independent implementation the SDK is tested against.

Packet: ``FF FF FD 00 | ID | LEN_L LEN_H | INST | params... | CRC_L CRC_H`` with LEN = bytes
after LEN (instruction, parameters after stuffing, CRC). CRC-16: polynomial 0x8005, initial
0, MSB first, no reflection, no final XOR, over every byte from the first FF to the last
parameter. Byte stuffing inserts ``FD`` after every ``FF FF FD`` in instruction...params.
(ROBOTIS e-manual, "DYNAMIXEL Protocol 2.0".)

The Python SDK does not stuff what it sends (its ``txPacket`` ignores ``addStuffing``'s
result), so the parser frames by LEN, accepts an unstuffed ``FF FF FD`` inside the
parameters, and de-stuffs only ``FF FF FD FD``. What the emulator sends is stuffed.
"""

from __future__ import annotations

from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_LENGTH = 1024  # the SDK's RXPACKET_MAX_LEN; a longer LEN is taken as a false header

PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, CLEAR = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08, 0x10
STATUS, SYNC_READ, SYNC_WRITE, FAST_SYNC_READ, BULK_READ, BULK_WRITE = 0x55, 0x82, 0x83, 0x8A, 0x92, 0x93

ERR_RESULT_FAIL, ERR_INSTRUCTION, ERR_CRC, ERR_DATA_RANGE = 0x01, 0x02, 0x03, 0x04
ERR_DATA_LENGTH, ERR_DATA_LIMIT, ERR_ACCESS, ERR_ALERT = 0x05, 0x06, 0x07, 0x80

CLEAR_MULTI_TURN_PARAMS = bytes([0x01, 0x44, 0x58, 0x4C, 0x22])


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """Protocol 2.0 CRC-16 of ``data``."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert ``FD`` after every ``FF FF FD`` (applied to instruction...params)."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def destuff(body: bytes) -> bytes:
    """Remove the ``FD`` of every ``FF FF FD FD``; an unstuffed ``FF FF FD`` stays as it is."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if (body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3
                and i + 1 < len(body) and body[i + 1] == 0xFD):
            i += 1  # skip the stuffing byte
        i += 1
    return bytes(out)


def build_packet(dxl_id: int, instruction: int, params: bytes = b"", *, stuffing: bool = True) -> bytes:
    """A complete packet with LEN and CRC; ``stuffing=False`` reproduces what the SDK sends."""
    body = bytes([instruction]) + bytes(params)
    if stuffing:
        body = stuff(body)
    head = HEADER + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little") + body
    return head + crc16(head).to_bytes(2, "little")


def build_status(dxl_id: int, err: int, params: bytes = b"") -> bytes:
    """A status packet (instruction 0x55) with ERR byte and parameters, stuffed."""
    return build_packet(dxl_id, STATUS, bytes([err]) + bytes(params))


@dataclass(frozen=True)
class Packet:
    """One received packet: ``params`` de-stuffed, ``raw`` exactly as it came off the wire."""

    id: int
    instruction: int
    params: bytes
    raw: bytes


class PacketParser:
    """Incremental parser: :meth:`feed` bytes, get complete packets with a good CRC.

    Packets with a bad CRC are counted in :attr:`crc_errors` and dropped, as a servo does.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.crc_errors = 0

    @property
    def pending(self) -> int:
        """Bytes held while waiting for the rest of a packet."""
        return len(self._buf)

    def reset(self) -> None:
        """Forget a partial packet (e.g. after an inter-byte timeout)."""
        self._buf.clear()

    def feed(self, data: bytes) -> list[Packet]:
        self._buf += data
        packets = []
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # Keep a possible partial header at the end.
                keep = next((k for k in (3, 2, 1) if buf.endswith(HEADER[:k])), 0)
                del buf[:len(buf) - keep]
                break
            if start:
                del buf[:start]
            if len(buf) < 7:
                break
            length = int.from_bytes(buf[5:7], "little")
            if length < 3 or length > MAX_LENGTH:
                del buf[:1]  # a false header: resynchronise on the next one
                continue
            if len(buf) < 7 + length:
                break
            raw = bytes(buf[:7 + length])
            if crc16(raw[:-2]) != int.from_bytes(raw[-2:], "little"):
                self.crc_errors += 1
                del buf[:1]
                continue
            del buf[:7 + length]
            body = destuff(raw[7:-2])
            packets.append(Packet(raw[4], body[0], body[1:], raw))
        return packets
