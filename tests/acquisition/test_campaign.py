import pytest

from acquisition.campaign import load_campaign
from acquisition.cli import main
from drivers.config import ConfigError

from .campaign_examples import CAMPAIGN
from .test_manual import SIM_RIG


def write(tmp_path, text):
    p = tmp_path / "campaign.toml"
    p.write_text(text)
    return p


def test_example_loads(tmp_path):
    c = load_campaign(write(tmp_path, CAMPAIGN))
    assert c.name == "grey-test" and c.grid.resolution == 4 and c.isotropic and c.reciprocal
    assert c.exposures_s == (0.02,) and c.repeats == 2 and c.dark_every == 10 and c.white_every_s == 20.0
    assert c.fingerprint == load_campaign(write(tmp_path, CAMPAIGN)).fingerprint
    assert c.fingerprint != load_campaign(write(tmp_path, CAMPAIGN.replace("seed = 1", "seed = 2"))).fingerprint


def test_explicit_lists(tmp_path):
    text = CAMPAIGN.replace("resolution = 4\nmax_zenith_deg = 80.0",
                            "theta_i_deg = [10, 30]\nphi_i_deg = [0]\ntheta_o_deg = [20, 40, 60]\nphi_o_deg = [90, 180]")
    c = load_campaign(write(tmp_path, text))
    assert c.grid.explicit and c.grid.size == 12


BAD = [
    ("[campaign]\nname", "[campaign]\ncolour = 'red'\nname", "campaign.colour: unknown key"),
    ('name = "grey-test"', 'name = ""', "campaign.name: must not be empty"),
    ('name = "grey-test"', "name = 3", "campaign.name: expected a string"),
    ("seed = 1", "seed = -1", "campaign.seed: must be >= 0"),
    ("seed = 1", "seed = 1.5", "campaign.seed: expected an integer"),
    ("resolution = 4", "resolution = 0", "grid.resolution: must lie in [1, 256]"),
    ("resolution = 4", "resolution = '4'", "grid.resolution: expected an integer"),
    ("max_zenith_deg = 80.0", "max_zenith_deg = 95.0", "grid.max_zenith_deg: must lie in (0, 90]"),
    ("max_zenith_deg = 80.0", "max_zenith_deg = 80.0\ntheta_i_deg = [10]", "cannot be combined with resolution"),
    ("resolution = 4\nmax_zenith_deg = 80.0", "theta_i_deg = [10]", "grid.phi_i_deg: is required"),
    ("resolution = 4\nmax_zenith_deg = 80.0", "", "grid.resolution: is required"),
    ("resolution = 4\nmax_zenith_deg = 80.0", "theta_i_deg = [10, 95]\nphi_i_deg = [0]\ntheta_o_deg = [10]\nphi_o_deg = [0]",
     "outside [0, 90]"),
    ("resolution = 4\nmax_zenith_deg = 80.0", "theta_i_deg = [10, 10]\nphi_i_deg = [0]\ntheta_o_deg = [10]\nphi_o_deg = [0]",
     "lists an angle twice"),
    ("resolution = 4\nmax_zenith_deg = 80.0", "theta_i_deg = []\nphi_i_deg = [0]\ntheta_o_deg = [10]\nphi_o_deg = [0]", "non-empty array"),
    ("resolution = 4\nmax_zenith_deg = 80.0", "theta_i_deg = ['a']\nphi_i_deg = [0]\ntheta_o_deg = [10]\nphi_o_deg = [0]",
     "expected numbers"),
    ("isotropic = true", "isotropic = 1", "symmetry.isotropic: expected true or false"),
    ("exposures_s = [0.02]", "exposures_s = []", "capture.exposures_s: expected at least one exposure"),
    ("exposures_s = [0.02]", "exposures_s = [0.02, -1]", "expected positive numbers of seconds"),
    ("exposures_s = [0.02]", "exposures_s = [0.02, 0.02]", "lists an exposure twice"),
    ("repeats = 2", "repeats = 0", "capture.repeats: must lie in [1, 1000]"),
    ("dark_every = 10", "dark_every = -5", "reference.dark_every: must be >= 0"),
    ("white_every_s = 20", "white_every_s = -1", "reference.white_every_s: must be >= 0"),
    ("white_reflectance = 0.99", "white_reflectance = 1.5", "reference.white_reflectance: must lie in (0, 1]"),
    ("white_reflectance = 0.99", "white_reflectance = 0.99\nwhite_config_deg = [0, 0, 180]", "expected [phi_i, theta_i, phi_o, theta_o]"),
    ("white_reflectance = 0.99", "white_reflectance = 0.99\nwhite_config_deg = [0, 95, 180, 10]", "zenith angles must lie in [0, 90]"),
    ("[reference]", "[references]", "references: unknown key"),
    ("[grid]", "[grid\n", "is not valid TOML"),
]


@pytest.mark.parametrize("old,new,expect", BAD, ids=[b[2][:40] for b in BAD])
def test_bad_campaign_files(tmp_path, old, new, expect):
    assert old in CAMPAIGN
    path = write(tmp_path, CAMPAIGN.replace(old, new, 1))
    with pytest.raises(ConfigError) as err:
        load_campaign(path)
    assert expect in str(err.value) and str(err.value).startswith(str(path))


@pytest.mark.parametrize("old,new,expect", BAD[:8] + [
    ("exposures_s = [0.02]", "exposures_s = [0.02, 0.2]", "needs a camera"),
    ("white_reflectance = 0.99", "white_reflectance = 0.99\nwhite_config_deg = [0, 0, 0, 2]", "cannot be measured on rig"),
])
def test_bad_campaigns_from_the_cli_write_nothing(tmp_path, capsys, old, new, expect):
    path = write(tmp_path, CAMPAIGN.replace(old, new, 1))
    out = tmp_path / "run"
    assert main(["run", str(path), "--rig", str(SIM_RIG), "--out", str(out), "--simulate"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and expect in err and "Traceback" not in err
    assert not out.exists()
    assert main(["plan", str(path), "--rig", str(SIM_RIG)]) == 2
