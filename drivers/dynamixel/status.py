"""Servo health reports: what ``gonio status`` prints.

:func:`read_status` reports one configured servo (position in joint degrees);
:func:`ping_all` finds whatever answers on a port without any configuration (position in
motor-shaft degrees), for commissioning a bus.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterable

from ..errors import DeviceTimeoutError, ProtocolError
from .control_table import (
    MODELS_BY_NUMBER,
    TICKS_PER_TURN,
    VOLTAGE_UNIT_V,
    XM430_W350,
    decode_hardware_error,
    model_name,
)
from .link import SdkLink

if TYPE_CHECKING:
    from .servo import Servo


@dataclass(frozen=True)
class ServoStatus:
    """One servo's state.

    Attributes
    ----------
    axis : str or None
        Axis name (None from :func:`ping_all`).
    id : int
    model : str
        Model name, or ``"model <number>"`` for a model not tabled here.
    model_number : int
    firmware : int
    position_deg : float
        Joint degrees for a configured axis; motor-shaft degrees from :func:`ping_all`.
    temperature_C : float
        Present Temperature, °C.
    voltage_V : float
        Present Input Voltage, V.
    torque_on : bool
    hardware_error_status : int
        Raw Hardware Error Status (70).
    hardware_errors : tuple of str
        Its decoded bits, e.g. ``("overload",)``; empty when healthy.
    """

    axis: str | None
    id: int
    model: str
    model_number: int
    firmware: int
    position_deg: float
    temperature_C: float
    voltage_V: float
    torque_on: bool
    hardware_error_status: int
    hardware_errors: tuple[str, ...]


#: The registers a status report reads, as three contiguous blocks (the same addresses on
#: every X-series model): Model Number … Firmware Version, Torque Enable … Hardware Error
#: Status, Present Position … Present Temperature.
_BLOCKS = (("Model Number", "Firmware Version"), ("Torque Enable", "Hardware Error Status"),
           ("Present Position", "Present Temperature"))


def _read_blocks(link: SdkLink, ids: list[int], timeout_s: float = 1.0) -> dict[int, dict[str, int]]:
    """The status registers of every servo in ``ids``: one Sync Read per block for all of them
    (3 round trips on the wire, where one read per block and servo would take 3 per servo);
    a servo whose reply was lost or garbled is read alone, for the retry policy's remaining
    attempts (:meth:`~.link.SdkLink.read_alone`)."""
    values: dict[int, dict[str, int]] = {i: {} for i in ids}
    for first, last in _BLOCKS:
        a, b = XM430_W350[first], XM430_W350[last]
        length = b.address + b.size - a.address
        replies, missing = link.sync_read_answers(a.address, length, ids)
        for dxl_id in missing:  # a reply lost or garbled: that servo is asked again on its own
            replies[dxl_id] = link.read_alone(dxl_id, a.address, length, timeout_s)
        for dxl_id, (data, _) in replies.items():
            table = MODELS_BY_NUMBER.get(values[dxl_id].get("Model Number", 0), XM430_W350)
            values[dxl_id].update(table.decode(a.address, data))
    return values


def _status(axis: str | None, dxl_id: int, model_number: int, position_deg: float, v: dict[str, int]) -> ServoStatus:
    return ServoStatus(
        axis=axis, id=dxl_id, model=model_name(model_number), model_number=model_number,
        firmware=v["Firmware Version"], position_deg=position_deg,
        temperature_C=float(v["Present Temperature"]),
        voltage_V=round(v["Present Input Voltage"] * VOLTAGE_UNIT_V, 1),
        torque_on=bool(v["Torque Enable"]), hardware_error_status=v["Hardware Error Status"],
        hardware_errors=decode_hardware_error(v["Hardware Error Status"]))


def read_status(link: SdkLink, servo: "Servo", timeout_s: float = 1.0) -> ServoStatus:
    """Status of one configured servo (position in joint degrees)."""
    v = _read_blocks(link, [servo.id], timeout_s)[servo.id]
    return _status(servo.name, servo.id, v["Model Number"], servo.observe(v["Present Position"]), v)


def ping_all(port: str, baudrate: int, ids: Iterable[int] | None = None, *,
             retries: int | None = None) -> list[ServoStatus]:
    """Find the servos answering on a port and report each.

    Parameters
    ----------
    port : str
        Serial device.
    baudrate : int
        Bits per second.
    ids : iterable of int, optional
        Ids to report, read together (one Sync Read per register block); when one of them
        does not answer, each is pinged to find which (an absent id costs about 35 ms per
        attempt on a wire, more over a pty: :data:`.link.PTY_REPLY_ALLOWANCE_S`). None sends
        one broadcast ping (the SDK then waits its whole window, about 0.8 s at 1 Mbps).
    retries : int, optional
        Extra attempts per missing reply; by default the retry policy's
        (:mod:`drivers.dynamixel.retry`), as for every transaction.

    Returns
    -------
    list of ServoStatus
        By id; ``position_deg`` is motor-shaft degrees (no gear ratio or zero offset known).
    """
    link = SdkLink(port, baudrate, retries=retries)
    link.open()
    try:
        with link.lock:
            if ids is None:
                found = sorted(link.broadcast_ping())
            else:
                found = list(ids)
                if found:
                    try:
                        return _reports(_read_blocks(link, found))
                    except (DeviceTimeoutError, ProtocolError):  # someone is missing: find who answers
                        found = [dxl_id for dxl_id in found if _answers(link, dxl_id)]
            return _reports(_read_blocks(link, found)) if found else []
    finally:
        link.close()


def _answers(link: SdkLink, dxl_id: int) -> bool:
    try:
        link.ping(dxl_id)
    except DeviceTimeoutError:
        return False
    return True


def _reports(values: dict[int, dict[str, int]]) -> list[ServoStatus]:
    return [_status(None, dxl_id, v["Model Number"], v["Present Position"] * 360.0 / TICKS_PER_TURN, v)
            for dxl_id, v in sorted(values.items())]
