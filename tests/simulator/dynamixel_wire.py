"""The Dynamixel emulator fed raw packets with pyserial over its pty: what its tests share."""

from __future__ import annotations

from simulator.emulators import dynamixel_protocol as p

from ..waiting import wait_until

H = bytes.fromhex
# How long to listen for a reply that must not come, once the emulator has taken the packet
# in (a reply would follow at once); a slow machine can only make it listen longer.
NO_REPLY_S = 0.05


def ask(line, packet: bytes, reply_len: int) -> bytes:
    line.write(packet)
    return line.read(reply_len)


def status(line, dxl_id, inst, params=b"", extra=0):
    """Send an instruction, return the parsed status packet."""
    line.write(p.build_packet(dxl_id, inst, params))
    head = line.read(7)
    assert len(head) == 7, "no status packet"
    rest = line.read(int.from_bytes(head[5:7], "little"))
    return p.PacketParser().feed(head + rest)[0]


def write(line, dxl_id, address, data):
    return status(line, dxl_id, p.WRITE, address.to_bytes(2, "little") + data).params[0]


def read(line, dxl_id, address, length):
    reply = status(line, dxl_id, p.READ, address.to_bytes(2, "little") + length.to_bytes(2, "little"))
    return reply.params[0], reply.params[1:]


def taken_in(emu):
    """Packets the emulator has parsed or rejected; once counted, a packet is fully handled."""
    stats = emu.stats()
    return stats["packets_in"] + stats["crc_errors"]


def silent(emu, line, packet):
    """Send ``packet``; True if no reply comes once the emulator has handled it."""
    before = taken_in(emu)
    line.write(packet)
    wait_until(lambda: taken_in(emu) > before, "the emulator to take the packet in")
    timeout, line.timeout = line.timeout, NO_REPLY_S
    try:
        return line.read(1) == b""
    finally:
        line.timeout = timeout
