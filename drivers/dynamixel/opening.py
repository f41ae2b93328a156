"""Opening a bus: the axis configs checked against each other, then every servo found and configured.

:func:`check_unique` runs before anything is sent. :func:`configure_servos` pings every
servo and checks its model first (nothing changes on any servo until all are found), then
configures each (:meth:`~.servo.Servo.configure`: Status Return Level 2, torque off, Extended
Position mode, profile from the config, goal := present, torque on); a hardware error found
latched is cleared then by a reboot (:meth:`~.servo.Servo.recover`), not on the first move.
"""

from __future__ import annotations

import logging
from typing import Sequence

from ..axis_config import AxisConfig, AxisConfigError
from ..clock import Clock
from ..errors import DeviceTimeoutError, NotConnectedError
from .link import SdkLink
from .servo import Recovery, Servo

log = logging.getLogger(__name__)


def check_unique(port: str, configs: list[AxisConfig]) -> None:
    """Raise :class:`~drivers.axis_config.AxisConfigError` unless the axes share one ``bus``
    name and have unique names and ids."""
    names: set[str] = set()
    ids: dict[int, str] = {}
    for cfg in configs:
        if cfg.bus != configs[0].bus:
            raise AxisConfigError(cfg.name, "bus", f"{cfg.bus!r} differs from {configs[0].bus!r} of axis "
                                  f"{configs[0].name!r} on the same port {port}")
        if cfg.name in names:
            raise AxisConfigError(cfg.name, "name", f"{cfg.name!r} is used twice on {port}")
        if cfg.id in ids:
            raise AxisConfigError(cfg.name, "id", f"{cfg.id} is already used by axis {ids[cfg.id]!r} on {port}")
        names.add(cfg.name)
        ids[cfg.id] = cfg.name


def configure_servos(link: SdkLink, clock: Clock, servos: Sequence[Servo], recoveries: list[Recovery]) -> None:
    """Ping every servo and check its model, then configure each; the reboots that cleared a
    latched hardware error are appended to ``recoveries``.

    Raises
    ------
    NotConnectedError
        A servo does not answer, or its model differs from its config.
    HardwareFault
        A servo's latched hardware error survives a reboot.
    """
    with link.lock:
        for servo in servos:
            _find_servo(link, servo)
        for servo in servos:
            _open_servo(link, clock, servo, recoveries)


def _find_servo(link: SdkLink, servo: Servo) -> None:
    try:
        model_number, _ = link.ping(servo.id)
    except DeviceTimeoutError as exc:
        raise NotConnectedError(f"axis {servo.name}", f"no Dynamixel answers at id {servo.id} on {link.port_name} at "
                                f"{link.baudrate} baud ({exc}); check power, wiring, id and baud rate") from exc
    servo.check_model(link, model_number)


def _open_servo(link: SdkLink, clock: Clock, servo: Servo, recoveries: list[Recovery]) -> None:
    hw_error = servo.configure(link)
    if hw_error:  # latched before we came: clear it now rather than on the first move
        recoveries.append(servo.recover(link, clock, hw_error))
    else:
        servo.unwrap_at_open(servo.last_raw)
    deg = servo.observe(servo.last_raw)
    log.info("axis %s: %s id %d on %s ready at %.3f deg (firmware %s)", servo.name, servo.table.name,
             servo.id, link.port_name, deg, servo.firmware)
