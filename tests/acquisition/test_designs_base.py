"""acquisition.designs.base (and the registry of acquisition/designs/__init__.py): every design kind
supplies what gonio asks of a design — its keys, whether [grid] places it, the matrix it bins
into, its configurations with their structural codes, its description and summary, its
trade-off settings — so that nothing outside its module compares kind strings; another kind's
key is refused naming the kind it belongs to; the structural reasons follow the rig's in a
plan; a centre computed to lie on the zenith limit is not beyond it."""

from __future__ import annotations

import dataclasses
import tomllib

import numpy as np
import pytest

from acquisition.campaign import KEYS, parse_campaign
from acquisition.designs import DESIGN_KEYS, DESIGN_KINDS, DESIGNS, HalfDiffDesign, half_diff_configurations
from acquisition.designs.base import SCATTERED_MATRIX_RESOLUTION, STRUCTURAL_REASONS, StudyVariant
from acquisition.planner import PLAN_REASONS, REASONS
from acquisition.study.tradeoff import TradeoffRow
from drivers.config import ConfigError
from drivers.rig import load_rig

from ..folders import DEFAULTS

#: A campaign file of each kind, its [design] table in {design} (and [grid] for the uniform one).
BASE = """
[campaign]
name = "{kind}"
seed = 2

{design}
[grid]
{grid}max_zenith_deg = 80.0

[symmetry]
isotropic = true
reciprocal = true

[capture]
exposures_s = [0.02]
"""
TABLES = {
    "uniform": ("", "resolution = 3\n"),
    "half-diff": ('[design]\nkind = "half-diff"\ntheta_h_steps = 3\ntheta_d_steps = 3\nphi_d_steps = 4\n', ""),
    "adaptive": ('[design]\nkind = "adaptive"\nbudget_h = 0.05\npilot_steps = 4\n', ""),
    "random": ('[design]\nkind = "random"\ncount = 50\n', ""),
}


def campaign_of(kind: str, design: str | None = None):
    table, grid = TABLES[kind]
    text = BASE.format(kind=kind, design=table if design is None else design, grid=grid)
    return parse_campaign(tomllib.loads(text), f"{kind}.toml", text)


@pytest.fixture(scope="module")
def rig():
    return load_rig(DEFAULTS / "demo_rig.toml")


def test_every_kind_is_registered_and_has_a_campaign_here():
    assert set(TABLES) == set(DESIGNS) == set(DESIGN_KINDS)  # a new design: give it a campaign above
    assert DESIGN_KINDS[0] == "uniform" and KEYS["design"] == DESIGN_KEYS
    assert DESIGN_KEYS[0] == "kind" and set(DESIGN_KEYS[1:]) == {k for d in DESIGNS.values() for k in d.KEYS}
    assert len(DESIGN_KEYS) == len(set(DESIGN_KEYS))


@pytest.mark.parametrize("kind", list(TABLES))
def test_a_design_supplies_what_gonio_asks_of_it(kind, rig):
    cls = DESIGNS[kind]
    c = campaign_of(kind)
    d = c.design
    assert isinstance(d, cls) and d.kind == kind
    assert isinstance(cls.KEYS, tuple) and all(isinstance(k, str) and k != "kind" for k in cls.KEYS)
    assert isinstance(cls.FOREIGN_NOTE, str) and isinstance(cls.USES_GRID, bool)
    assert cls.OWN_MATRIX in (None, "standard", "half-diff")
    assert cls.STUDY_VALUE in {f.name for f in dataclasses.fields(TradeoffRow)}
    p_i, t_i, p_o, t_o, code = d.configurations(c, rig)
    n = len(p_i)
    assert n > 0 and all(len(a) == n for a in (t_i, p_o, t_o)) and (code is None or len(code) == n)
    assert np.all((p_i > -180) & (p_i <= 180)) and np.all((p_o > -180) & (p_o <= 180))  # φ wrapped
    if code is not None:
        assert set(np.unique(code).tolist()) <= set(range(len(STRUCTURAL_REASONS) + 1))
    assert (d.describe() is None) == (d.summary() is None) == (kind == "uniform")  # the grid's lines say it
    if d.summary() is not None:
        assert d.summary()["kind"] == kind
    assert isinstance(d.keys(c), str) and d.keys(c).startswith("[")
    resolution = d.matrix_resolution(c)
    assert resolution == (SCATTERED_MATRIX_RESOLUTION if cls.OWN_MATRIX is None else resolution) and resolution >= 1
    v = cls.study_variant(4, True, "isotropic+reciprocal")
    assert isinstance(v, StudyVariant) and v.tag and v.where
    assert isinstance(cls.study_label(4), str) and isinstance(cls.study_point(4), str)


@pytest.mark.parametrize("kind", [k for k in TABLES if k != "uniform"])
def test_only_the_uniform_design_takes_a_grid_resolution(kind):
    assert not DESIGNS[kind].USES_GRID and DESIGNS["uniform"].USES_GRID
    table, _ = TABLES[kind]
    text = BASE.format(kind=kind, design=table, grid="resolution = 4\n")
    with pytest.raises(ConfigError, match=rf'^{kind}\.toml: grid\.resolution: does not apply with \[design\] kind = "{kind}"'):
        parse_campaign(tomllib.loads(text), f"{kind}.toml", text)


@pytest.mark.parametrize("kind", list(TABLES))
def test_another_kinds_key_is_refused_naming_the_kind_it_belongs_to(kind):
    for owner, other in DESIGNS.items():
        foreign = [k for k in other.KEYS if k not in DESIGNS[kind].KEYS]
        if owner == kind or not foreign:
            continue
        table = TABLES[kind][0] or f'[design]\nkind = "{kind}"\n'
        with pytest.raises(ConfigError) as e:
            campaign_of(kind, table + f"{foreign[0]} = 4\n")
        assert str(e.value) == (f'{kind}.toml: design.{foreign[0]}: applies to kind = "{owner}"'
                                f"{DESIGNS[kind].FOREIGN_NOTE}")


def test_the_structural_reasons_follow_the_rigs_in_a_plan():
    assert PLAN_REASONS == REASONS + STRUCTURAL_REASONS
    assert STRUCTURAL_REASONS == ("below-horizon", "beyond-zenith-limit")


def test_a_centre_on_the_zenith_limit_is_not_beyond_it():
    d = HalfDiffDesign("half-diff", 4, 4, 4, 1)
    _, t_i, _, t_o, code = half_diff_configurations(d, 90.0)
    k = int(np.flatnonzero((code == 0) & (t_o > 30) & (t_o > t_i))[0])
    limit = float(t_o[k])  # a zenith limit the computed centre lies on, to the last bit
    assert half_diff_configurations(d, limit)[4][k] == 0
    assert half_diff_configurations(d, limit - 1e-6)[4][k] == 2  # a micro-degree inside: beyond it
