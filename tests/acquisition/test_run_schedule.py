"""acquisition.run.schedule: when darks and whites are taken — the one rule for stop-and-go items,
fly items of several configurations, the vectorized study path and the estimate — and what
they cost."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from acquisition.campaign import Campaign
from acquisition.run.schedule import (
    DARK,
    ITEM,
    LIGHT_SWITCH_S,
    WHITE,
    dark_before,
    dark_items,
    dark_mask,
    reference_counts,
    reference_steps,
    reference_time_s,
    takes_darks,
    white_due,
    white_move_s,
)
from drivers.rig import load_rig

from .test_manual import SIM_RIG

CAMPAIGN = Campaign("cadence", dark_every=10, white_every_s=20.0)


@pytest.fixture(scope="module")
def rig():
    return load_rig(SIM_RIG)


def dark_corrected(rig):
    return replace(rig, detector=replace(rig.detector, options={**rig.detector.options, "dark_corrected": True}))


def test_darks_are_asked_for_and_not_done_by_the_detector(rig):
    assert takes_darks(CAMPAIGN, rig)
    assert not takes_darks(replace(CAMPAIGN, dark_every=0), rig)
    assert not takes_darks(CAMPAIGN, dark_corrected(rig))


@pytest.mark.parametrize("n", [0, 1, 9, 10, 11, 25, 40])
def test_one_configuration_items_take_a_dark_every_dark_every_items_whichever_way_asked(rig, n):
    expected = set(range(0, n, 10))
    assert dark_before(CAMPAIGN, rig, [1] * n) == expected
    assert set(dark_items(CAMPAIGN, rig, n)) == expected
    assert set(np.flatnonzero(dark_mask(CAMPAIGN, rig, np.arange(n)))) == expected
    assert reference_counts(CAMPAIGN, rig, n, 0.0)[0] == reference_counts(CAMPAIGN, rig, [1] * n, 0.0)[0] == len(expected)


def test_an_item_of_several_configurations_takes_its_dark_when_it_passes_a_multiple(rig):
    # configurations before each item: 0, 4, 8, 12, 16, 20, 23; the multiples 10 and 20 passed by items 2 and 4
    assert dark_before(CAMPAIGN, rig, [4, 4, 4, 4, 4, 3, 1]) == {0, 3, 5}
    assert dark_before(CAMPAIGN, rig, [25, 1, 1]) == {0, 1}  # one long segment past two multiples: one dark
    assert dark_before(CAMPAIGN, rig, []) == set()


def test_no_darks_without_a_cadence_or_with_a_self_correcting_detector(rig):
    for campaign, r in ((replace(CAMPAIGN, dark_every=0), rig), (CAMPAIGN, dark_corrected(rig))):
        assert dark_before(campaign, r, [1] * 30) == set() and list(dark_items(campaign, r, 30)) == []
        assert not dark_mask(campaign, r, np.arange(30)).any()
        assert reference_counts(campaign, r, 30, 0.0)[0] == 0


def test_a_white_is_due_first_and_then_every_white_every_s():
    assert white_due(None, 0.0, 20.0)
    assert not white_due(0.0, 19.999, 20.0) and white_due(0.0, 20.0, 20.0) and white_due(5.0, 30.0, 20.0)


class Clock:
    """A run's hardware clock as reference_steps reads it: an item takes ``item_s``."""

    def __init__(self, item_s: float):
        self.t, self.item_s, self.last_white = 0.0, item_s, None

    def run(self, steps):
        out = []
        for kind, i in steps:
            out.append((kind, i))
            if kind == WHITE:
                self.last_white = self.t
            elif kind == ITEM:
                self.t += self.item_s
        return out


def test_the_steps_bracket_the_run_with_whites_and_follow_the_clock():
    clock = Clock(8.0)
    steps = clock.run(reference_steps(CAMPAIGN, 5, 0, {0, 3}, set(), set(), lambda: clock.last_white, lambda: clock.t))
    assert steps == [(DARK, 0), (WHITE, 0), (ITEM, 0), (ITEM, 1), (ITEM, 2),
                     (DARK, 3), (WHITE, 3), (ITEM, 3),  # 24 s since the first white
                     (ITEM, 4), (WHITE, 5)]  # and one at the end
    assert [s for s in clock.run(reference_steps(CAMPAIGN, 0, 0, {0}, set(), set(), lambda: None, lambda: 0.0))] == []


def test_a_resumed_run_takes_no_reference_the_journal_holds():
    clock = Clock(8.0)
    clock.last_white = 0.0
    clock.t = 16.0  # items 0 and 1 done, with the dark and the white before item 0
    steps = clock.run(reference_steps(CAMPAIGN, 5, 2, {0, 3}, {0}, {0}, lambda: clock.last_white, lambda: clock.t))
    assert steps[0] == (ITEM, 2) and (DARK, 0) not in steps and (WHITE, 0) not in steps
    assert steps[-1] == (WHITE, 5)
    done = Clock(8.0)  # finished but for the closing white: only that
    assert done.run(reference_steps(CAMPAIGN, 5, 5, {0, 3}, {0, 3}, {0, 3}, lambda: 0.0, lambda: 40.0)) == [(WHITE, 5)]
    assert done.run(reference_steps(CAMPAIGN, 5, 5, {0, 3}, {0, 3}, {0, 3, 5}, lambda: 40.0, lambda: 40.0)) == []


def test_without_a_white_cadence_there_are_no_whites(rig):
    campaign = replace(CAMPAIGN, white_every_s=0.0)
    steps = list(reference_steps(campaign, 4, 0, {0}, set(), set(), lambda: None, lambda: 0.0))
    assert WHITE not in {k for k, _ in steps} and steps[0] == (DARK, 0)
    assert reference_counts(campaign, rig, 40, 3600.0)[1] == 0


def test_the_estimate_counts_whites_at_both_ends_and_by_the_cadence(rig):
    assert reference_counts(CAMPAIGN, rig, 25, 0.0) == (3, 2)
    assert reference_counts(CAMPAIGN, rig, 25, 59.9) == (3, 4)  # + 59.9 // 20
    assert reference_counts(CAMPAIGN, rig, 0, 100.0) == (0, 0)  # nothing measured: nothing to reference
    assert reference_counts(CAMPAIGN, rig, [4, 4, 4, 4, 4, 3, 1], 40.0) == (3, 4)


def test_the_cost_of_references(rig):
    move = white_move_s(rig)
    assert move > 0 and white_move_s(replace(rig, settle_s=rig.settle_s + 0.25)) == pytest.approx(move + 0.5, rel=1e-15)
    assert reference_time_s(rig, 3, 0, 0.5) == pytest.approx(3 * (0.5 + 2 * LIGHT_SWITCH_S), rel=1e-15)
    assert reference_time_s(rig, 3, 2, 0.5) == pytest.approx(3 * (0.5 + 2 * LIGHT_SWITCH_S) + 2 * (0.5 + move), rel=1e-15)
    # a white's moves are bounded by the slowest axis: slow one down and they take longer
    name = next(iter(rig.axes))
    slow = replace(rig, axes={**rig.axes, name: replace(rig.axes[name], max_velocity_deg_s=rig.axes[name].max_velocity_deg_s / 10)})
    assert white_move_s(slow) > move
