"""What a bench reads back once it has made itself safe: the claims a stopped run ends with.

A run that stops — Ctrl-C, SIGTERM, a device failure — ends with one line, and that line says
what was *verified*, never what was merely attempted. :meth:`acquisition.run.bench.Bench.close`
takes the readings after its last safety action and before the devices close
(:func:`read_safe_state`): the arms' positions read back from the servos (at park, or where
they are, or that they could not be read), the servos whose torque reads off, and the light's
state as its driver reads it back (a serial shutter answers ``STATE?``; a light whose driver
cannot read its state is said to have been switched off without verification).
:meth:`SafeState.describe` is the text ``gonio run`` prints after ``read back:``, e.g.
``arms at park and light off`` or ``arms NOT at park (light_azimuth 45.00, light_zenith 40.08
deg; torque off on light_zenith) and light off``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Mapping

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SafeState:
    """The bench as read back after the safety actions (module notes).

    Attributes
    ----------
    positions_deg : dict of str to float, or None
        Joint positions read back [deg]; None when there are no arms or they could not be read.
    positions_error : str or None
        Why the positions could not be read.
    off_park : tuple of str
        Axes further than their ``tolerance_deg`` from their ``park_deg``.
    torque_off : tuple of str
        Axes whose servo reports its torque off (only axes that report a servo status).
    light_on : bool or None
        The light's state read back; None when there is no light or it could not be read.
    light_note : str
        What else is known of the light: why it could not be read or switched off.
    has_arms, has_light : bool
        Whether the bench has them at all.
    """

    positions_deg: Mapping[str, float] | None = None
    positions_error: str | None = None
    off_park: tuple[str, ...] = ()
    torque_off: tuple[str, ...] = ()
    light_on: bool | None = None
    light_note: str = ""
    has_arms: bool = True
    has_light: bool = True

    @property
    def parked(self) -> bool:
        """Every arm read back at its park position."""
        return self.positions_deg is not None and not self.off_park

    def arms_text(self) -> str:
        if not self.has_arms:
            return "no arms"
        torque = f"torque off on {', '.join(self.torque_off)}" if self.torque_off else ""
        if self.positions_deg is None:
            return f"arm positions unreadable ({self.positions_error})"
        if self.parked:
            return f"arms at park ({torque})" if torque else "arms at park"
        where = ", ".join(f"{n} {v:.2f}" for n, v in self.positions_deg.items())
        return f"arms NOT at park ({where} deg{'; ' + torque if torque else ''})"

    def light_text(self) -> str:
        if not self.has_light:
            return "no light"
        note = f" ({self.light_note})" if self.light_note else ""
        if self.light_on is None:
            return f"light switched off, its state not verified{note}"
        return f"light ON{note}" if self.light_on else "light off"

    def describe(self) -> str:
        """One line's worth: ``arms at park and light off``, or what else was read back."""
        return f"{self.arms_text()} and {self.light_text()}"


def read_safe_state(rig, axes, light, light_off_error: str = "") -> SafeState:
    """Read the arms and the light back (never raises: what cannot be read is said so).

    ``axes``: the bench's AxisGroup (or None), ``light``: its LightSource (or None),
    ``light_off_error``: what switching the light off raised, if it did.
    """
    positions, error = None, None
    off_park: tuple[str, ...] = ()
    torque_off: tuple[str, ...] = ()
    if axes is not None:
        try:
            positions = {n: float(v) for n, v in axes.positions_deg().items()}
        except Exception as exc:  # the line says so rather than guessing
            error = str(exc) or type(exc).__name__
        if positions is not None:
            off_park = tuple(n for n, v in positions.items()
                             if n in rig.axes and abs(v - rig.axes[n].park_deg) > rig.axes[n].tolerance_deg)
            torque_off = _torque_off(axes)
    light_on, note = None, light_off_error
    if light is not None:
        is_on = getattr(light, "is_on", None)
        if is_on is None:
            note = note or "its driver cannot read the state back"
        else:
            try:
                light_on = bool(is_on())
            except Exception as exc:
                note = f"its state could not be read: {exc}"
    return SafeState(positions, error, off_park, torque_off, light_on, note if light_on is not False else "",
                     has_arms=axes is not None, has_light=light is not None)


def _torque_off(axes) -> tuple[str, ...]:
    """The axes whose servo reports its torque off (axes that report no status: none)."""
    status = getattr(axes, "status", None)
    if status is None:
        return ()
    try:
        report = status()
    except Exception as exc:  # positions were read: the torque is a detail
        log.info("servo status not read for the final line: %s", exc)
        return ()
    return tuple(n for n, s in report.items() if getattr(s, "torque_on", True) is False)
