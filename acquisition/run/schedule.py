"""The reference cadence: when a run takes its darks and whites, and what they cost.

One rule for every runner, every estimate and the fast study path:

- **darks** (light off; none when the detector corrects its own dark, :func:`takes_darks`):
  before the first measuring item, and before each item with which the configurations
  measured so far pass another multiple of ``dark_every``. A stop-and-go item is one
  configuration, so that is every ``dark_every`` samples; a fly segment covers several.
- **whites** (or drift references, whichever the white strategy takes): at the start,
  before an item when ``white_every_s`` of hardware time has passed since the last one
  (decided from the clock as the run goes, :func:`white_due`), and at the end, so that
  drift is bracketed.
- **cost** (the planner's estimate): a dark is a capture plus the light switched off and on;
  a white a capture plus a move to the white configuration and back, bounded by the slowest
  axis's half range (:func:`white_move_s`); their number from the measured time
  (:func:`reference_counts`).
"""

from __future__ import annotations

from collections.abc import Callable, Container, Iterator, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

    from acquisition.campaign import Campaign
    from drivers.rig import RigConfig

#: Time to switch the light for a dark measurement (shutter travel) [s].
LIGHT_SWITCH_S = 0.05
#: The longest a move may take before the runner calls it a fault [s] (and the fast path too).
MOVE_TIMEOUT_S = 300.0

DARK, WHITE, ITEM = "dark", "white", "item"


def takes_darks(campaign: Campaign, rig: RigConfig) -> bool:
    """Whether the run takes dark references: asked for, and not done by the detector itself."""
    return bool(campaign.dark_every) and not (rig.detector and rig.detector.options.get("dark_corrected", False))


def dark_before(campaign: Campaign, rig: RigConfig, sizes: Sequence[int]) -> set[int]:
    """The items a dark precedes, for items measuring ``sizes`` configurations each (module
    notes): the first, and each with which the configurations so far pass a multiple of
    ``dark_every``."""
    if not takes_darks(campaign, rig) or not len(sizes):
        return set()
    every, out, done = campaign.dark_every, {0}, 0
    for i, size in enumerate(sizes):
        if i and done // every > (done - sizes[i - 1]) // every:
            out.add(i)
        done += int(size)
    return out


def dark_items(campaign: Campaign, rig: RigConfig, sizes: Sequence[int] | int) -> Container[int]:
    """:func:`dark_before` as a container of items; for ``sizes`` an int (that many
    one-configuration items) a range, whatever the count."""
    if isinstance(sizes, int):
        return range(0, sizes, campaign.dark_every) if takes_darks(campaign, rig) else range(0)
    return dark_before(campaign, rig, sizes)


def dark_mask(campaign: Campaign, rig: RigConfig, ordinals: np.ndarray) -> np.ndarray:
    """:func:`dark_before` of one-configuration items, vectorized: whether item ``ordinals``
    is preceded by a dark."""
    import numpy as np

    if not takes_darks(campaign, rig):
        return np.zeros(len(ordinals), dtype=bool)
    return np.asarray(ordinals) % campaign.dark_every == 0


def white_due(last_white_t: float | None, now: float, every_s: float) -> bool:
    """Whether a white is due before the next item: none yet, or ``every_s`` has passed."""
    return last_white_t is None or now - last_white_t >= every_s


def reference_steps(campaign: Campaign, n_items: int, done: int, darks_before: Container[int], darks_done: set[int],
                    whites_done: set[int], last_white_t: Callable[[], float | None],
                    now: Callable[[], float]) -> Iterator[tuple[str, int]]:
    """The remaining steps of a run from item ``done`` on: ``(DARK | WHITE | ITEM, item)``,
    references by the cadence (module notes). A reference whose item the journal already
    holds one for (``darks_done``, ``whites_done``: their items) is not taken again;
    ``last_white_t()`` and ``now()`` are read as the run goes, after the step before."""
    for i in range(done, n_items):
        if i in darks_before and i not in darks_done:
            yield DARK, i
        if campaign.white_every_s and i not in whites_done and white_due(last_white_t(), now(), campaign.white_every_s):
            yield WHITE, i
        yield ITEM, i
    if campaign.white_every_s and n_items > 0 and n_items not in whites_done:
        yield WHITE, n_items


def reference_counts(campaign: Campaign, rig: RigConfig, sizes: Sequence[int] | int,
                     measured_s: float) -> tuple[int, int]:
    """(darks, whites) a run takes whose motion and captures last ``measured_s``: of items
    measuring ``sizes`` configurations each, or of ``sizes`` one-configuration items (whites
    at the start, every ``white_every_s``, and at the end)."""
    if isinstance(sizes, int):
        n = sizes
        darks = 1 + (n - 1) // campaign.dark_every if n and takes_darks(campaign, rig) else 0
    else:
        n = len(sizes)
        darks = len(dark_before(campaign, rig, sizes))
    whites = 2 + int(measured_s // campaign.white_every_s) if campaign.white_every_s and n else 0
    return darks, whites


def white_move_s(rig: RigConfig) -> float:
    """A white reference's moves: to its configuration and back, bounded by the slowest
    axis's half range, settling included."""
    from drivers.motion import trapezoid_time_s

    return 2 * max(float(trapezoid_time_s(0.5 * (a.max_deg - a.min_deg), a.max_velocity_deg_s,
                                          a.max_acceleration_deg_s2)) for a in rig.axes.values()) + 2 * rig.settle_s


def reference_time_s(rig: RigConfig, darks: int, whites: int, capture_s: float) -> float:
    """Hardware seconds of ``darks`` and ``whites``, each one configuration's captures
    (``capture_s``) plus its light switching or moves."""
    white_move = white_move_s(rig) if whites else 0.0
    return darks * (capture_s + 2 * LIGHT_SWITCH_S) + whites * (capture_s + white_move)
