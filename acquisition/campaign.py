"""The campaign file: what to measure, how often to take references, with what exposures.

```toml
[campaign]
name = "blue-paint-2027-01"
sample = "blue paint on aluminium"
seed = 1                          # for simulated runs

[grid]
resolution = 16                   # R steps in θ and in φ (the factorization's cells)
max_zenith_deg = 80.0
# or explicit lists instead of resolution (every combination is measured):
# theta_i_deg = [...], phi_i_deg = [...], theta_o_deg = [...], phi_o_deg = [...]

# [design]                        # optional; where the instrument measures (acquisition.designs)
# kind = "uniform"                # default: the [grid] above, as always
# kind = "half-diff"              # half/difference cell centres; [grid] then gives max_zenith_deg only
# kind = "random"                 # count = N configurations uniform in solid angle (the baseline)
# kind = "adaptive"               # stages decided from the data within budget_h planned hours
# theta_h_steps = 8               # θh cells (√-spaced), and with it the matrix resolution of gonio process
# theta_d_steps = 8
# phi_d_steps = 8                 # even with reciprocal = true (φd folds to [0, 180°))
# phi_h_steps = 8                 # only, and required, when isotropic = false

[symmetry]
isotropic = true                  # only φo − φi matters
reciprocal = true                 # f(ωi, ωo) = f(ωo, ωi)

[capture]
exposures_s = [0.01, 0.1, 1.0]    # a camera's HDR bracket, or the photocell's integration time
repeats = 1

[reference]
dark_every = 50                   # samples between dark measurements (light off); 0 = none
white_every_s = 1800              # hardware seconds between white references; 0 = none
white_reflectance = 0.99          # Spectralon
white_config_deg = [0.0, 0.0, 180.0, 45.0]   # (φi, θi, φo, θo) of the white measurement
white_mode = "changer"            # how the white standard gets into the beam (see below)

# [scan]                          # optional; how the arms measure (acquisition.scans.fly)
# mode = "stop-and-go"            # default: move, settle, read, at every configuration
# mode = "fly"                    # move along 1D paths while a photocell meter streams readings
# max_smear_deg = 0.5             # fly: path one integration window may sweep (sets the speed), or
# velocity_deg_s = 10.0           # fly: the lead joint's speed along each path, explicitly
```

``white_mode`` (with ``white_every_s`` > 0): ``"changer"`` — the rig's sample changer
(``[axes.sample_changer]`` and ``[changer]`` in the rig) turns the standard into the beam for
each white reference and the sample back after; ``"swap"`` — the simulated world swaps its
sample for a white Lambertian (simulated benches only; their default). A real bench needs a
mode: without one ``gonio run`` refuses to start. ``"operator"`` — for each white the arms
park and the terminal asks the operator to mount the standard (Enter), then, after the
measurement, to remount the sample; it needs a terminal (stdin a TTY) and refuses to start
without one; a dry run (``--simulate``) asks nothing and swaps. ``"calibration"`` — no
standard during the run: the absolute scale is a white calibration measured beforehand with
the standard mounted (``gonio calibrate radiometric white --rig RIG --campaign THIS.toml``,
then ``gonio run --calibration WHITE.toml``), and at the white cadence the runner re-measures
``white_config_deg`` on the sample itself (``drift`` rows) to follow the lamp; choose a
configuration where the sample reflects well.

Validated on load: errors name the file, the key and what was expected; unknown keys are
errors, said before any other (``budget_hours`` is an unknown key of ``[design]``, "did you
mean budget_h?", not a missing ``budget_h``); contradictions (a resolution *and* explicit
lists, a zenith beyond 90°) too. The file is UTF-8, a byte-order mark allowed.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from acquisition.designs import DESIGN_KEYS, DESIGN_KINDS, DESIGNS, DesignSettings, UniformDesign, parse_design
from drivers.config import Table, loads_toml, read_config_text

#: How a white standard gets into the beam (``[reference] white_mode``; acquisition.run.white).
WHITE_MODES = ("calibration", "changer", "operator", "swap")
#: How the arms measure (``[scan] mode``): stop at each configuration, or move along paths
#: while the detector streams (acquisition.scans.fly).
SCAN_MODES = ("stop-and-go", "fly")
#: A fly scan's default: the path one integration window may sweep [deg of the lead joint].
DEFAULT_MAX_SMEAR_DEG = 0.5

#: Every key of every table of a campaign file: a key outside these is refused as unknown,
#: naming the table and the key it most resembles, before any value is checked.
KEYS = {
    "": ("campaign", "grid", "design", "symmetry", "capture", "reference", "scan"),
    "campaign": ("name", "sample", "seed"),
    "grid": ("resolution", "max_zenith_deg", "theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg"),
    "design": DESIGN_KEYS,
    "symmetry": ("isotropic", "reciprocal"),
    "capture": ("exposures_s", "repeats"),
    "reference": ("dark_every", "white_every_s", "white_reflectance", "white_config_deg", "white_mode"),
    "scan": ("mode", "velocity_deg_s", "max_smear_deg"),
}


@dataclass(frozen=True)
class Scan:
    """``[scan]``: how the arms measure (``mode``), and a fly scan's speed along its paths.

    ``velocity_deg_s`` is the lead joint's profile velocity; when it is not given, it is
    ``max_smear_deg`` divided by the detector's integration window (so one reading averages
    over at most that much of the path), capped by the axes' maxima. Stop-and-go (the
    default, also without a ``[scan]`` table) has neither.
    """

    mode: str = "stop-and-go"
    velocity_deg_s: float | None = None
    max_smear_deg: float = DEFAULT_MAX_SMEAR_DEG


@dataclass(frozen=True)
class Grid:
    """Either a hemisphere grid (``resolution`` R) or explicit angle lists [deg]."""

    resolution: int | None = None
    max_zenith_deg: float = 90.0
    theta_i_deg: tuple[float, ...] = ()
    phi_i_deg: tuple[float, ...] = ()
    theta_o_deg: tuple[float, ...] = ()
    phi_o_deg: tuple[float, ...] = ()

    @property
    def explicit(self) -> bool:
        return self.resolution is None

    @property
    def size(self) -> int:
        if self.resolution is not None:
            return self.resolution**4
        return len(self.theta_i_deg) * len(self.phi_i_deg) * len(self.theta_o_deg) * len(self.phi_o_deg)


@dataclass(frozen=True)
class Campaign:
    name: str
    sample: str = ""
    seed: int = 0
    grid: Grid = Grid(resolution=8)
    isotropic: bool = False
    reciprocal: bool = False
    exposures_s: tuple[float, ...] = (0.02,)
    repeats: int = 1
    dark_every: int = 0
    white_every_s: float = 0.0
    white_reflectance: float = 0.99
    white_config_deg: tuple[float, float, float, float] = (0.0, 0.0, 180.0, 45.0)
    white_mode: str | None = None
    path: str = "<campaign>"
    #: The file's exact text: a changed campaign file is a different campaign.
    text: str = ""
    #: The sampling design ([design]; acquisition.designs): the uniform [grid] by default.
    design: DesignSettings = UniformDesign()
    #: How the arms measure ([scan]): stop and go at every configuration by default.
    scan: Scan = Scan()

    @property
    def fingerprint(self) -> str:
        """SHA-256 of the campaign as written (its text, or its fields when built in Python)."""
        fields = {k: v for k, v in self.__dict__.items() if k not in ("path", "text")}
        # the defaults: a campaign's fingerprint as before designs and scans existed
        if self.design == UniformDesign():
            fields.pop("design")
        if self.scan == Scan():
            fields.pop("scan")
        source = self.text or repr(fields)
        return hashlib.sha256(source.encode()).hexdigest()


def journal_campaign(meta: Mapping[str, str], folder: str | Path) -> Campaign | None:
    """The campaign a journal's meta holds (its text, as run), parsed; None for a campaign
    built in Python (no text). Errors name ``folder/campaign.toml``."""
    text = meta.get("campaign_text", "")
    if not text:
        return None
    where = Path(folder) / "campaign.toml"
    return parse_campaign(loads_toml(text, where), where, text)


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file; raises :class:`~drivers.config.ConfigError`."""
    text = read_config_text(path)
    return parse_campaign(loads_toml(text, path), path, text)


def _angle_list(t: Table, key: str, low: float, high: float) -> tuple[float, ...]:
    values = t.get(key, list)
    if not values:
        raise t.error(key, "expected a non-empty array of angles in degrees")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise t.error(key, f"expected numbers (degrees); got {v!r}")
        if not low <= v <= high:
            raise t.error(key, f"angle {v:g} deg is outside [{low:g}, {high:g}]")
        out.append(float(v))
    if len(set(out)) != len(out):
        raise t.error(key, f"lists an angle twice: {sorted(out)}")
    return tuple(out)


def _parse_grid(g: Table) -> Grid:
    lists = ("theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg")
    given = [k for k in lists if g.has(k)]
    if g.has("resolution"):
        if given:
            raise g.error(given[0], "cannot be combined with resolution (give either a resolution or all four lists)")
        resolution = g.get("resolution", int, check=lambda v: None if 1 <= v <= 256 else "must lie in [1, 256]")
        max_zenith = g.get("max_zenith_deg", float, 90.0,
                           check=lambda v: None if 0 < v <= 90 else "must lie in (0, 90]")
        grid = Grid(resolution, max_zenith)
    else:
        if not given:
            raise g.error("resolution",
                          "is required (or the four lists theta_i_deg, phi_i_deg, theta_o_deg, phi_o_deg)")
        missing = [k for k in lists if k not in given]
        if missing:
            raise g.error(missing[0], "is required with the other explicit lists")
        if g.has("max_zenith_deg"):
            raise g.error("max_zenith_deg",
                          "applies to a resolution grid; with explicit lists, list the zeniths you want")
        grid = Grid(None, 90.0, _angle_list(g, "theta_i_deg", 0, 90), _angle_list(g, "phi_i_deg", -360, 360),
                    _angle_list(g, "theta_o_deg", 0, 90), _angle_list(g, "phi_o_deg", -360, 360))
    g.finish()
    return grid


def _parse_design_grid(g: Table | None, kind: str) -> Grid:
    """[grid] beside a design that places the configurations itself: the zenith limit only."""
    if g is None:
        return Grid(None, 90.0)
    for key in ("resolution", "theta_i_deg", "phi_i_deg", "theta_o_deg", "phi_o_deg"):
        if g.has(key):
            raise g.error(key, f'does not apply with [design] kind = "{kind}" (the design places the configurations; '
                               f'[grid] may give max_zenith_deg only)')
    max_zenith = g.get("max_zenith_deg", float, 90.0, check=lambda v: None if 0 < v <= 90 else "must lie in (0, 90]")
    g.finish()
    return Grid(None, max_zenith)


def parse_campaign(data: Mapping[str, Any], path: str | Path = "<campaign>", text: str = "") -> Campaign:
    doc = Table(data, path, keys=KEYS[""])
    c = doc.table("campaign", keys=KEYS["campaign"])
    name = c.get("name", str, check=lambda v: None if v.strip() else "must not be empty")
    sample = c.get("sample", str, "")
    seed = c.get("seed", int, 0, check=lambda v: None if v >= 0 else "must be >= 0")
    c.finish()

    d = doc.table("design", None, keys=KEYS["design"])
    kind = d.get("kind", str, "uniform", choices=DESIGN_KINDS) if d is not None else "uniform"
    if DESIGNS[kind].USES_GRID:
        parse_design(d, kind, False, False)  # another design's key beside it: said before the grid's errors
        grid = _parse_grid(doc.table("grid", keys=KEYS["grid"]))
    else:
        grid = _parse_design_grid(doc.table("grid", None, keys=KEYS["grid"]), kind)

    s = doc.table("symmetry", None, keys=KEYS["symmetry"])
    isotropic = reciprocal = False
    if s is not None:
        isotropic = s.get("isotropic", bool, False)
        reciprocal = s.get("reciprocal", bool, False)
        s.finish()
    design = parse_design(d, kind, isotropic, reciprocal)
    if d is not None:
        d.finish()

    cap = doc.table("capture", None, keys=KEYS["capture"])
    exposures: tuple[float, ...] = (0.02,)
    repeats = 1
    if cap is not None:
        raw = cap.get("exposures_s", list, [0.02])
        if not raw:
            raise cap.error("exposures_s", "expected at least one exposure in seconds")
        for v in raw:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise cap.error("exposures_s", f"expected positive numbers of seconds; got {v!r}")
        if len(set(raw)) != len(raw):
            raise cap.error("exposures_s", f"lists an exposure twice: {raw}")
        exposures = tuple(sorted(float(v) for v in raw))
        repeats = cap.get("repeats", int, 1, check=lambda v: None if 1 <= v <= 1000 else "must lie in [1, 1000]")
        cap.finish()

    ref = doc.table("reference", None, keys=KEYS["reference"])
    dark_every, white_every, rho, white_cfg, white_mode = 0, 0.0, 0.99, (0.0, 0.0, 180.0, 45.0), None
    if ref is not None:
        dark_every = ref.get("dark_every", int, 0, check=lambda v: None if v >= 0 else "must be >= 0 (0 = no darks)")
        white_every = ref.get("white_every_s", float, 0.0,
                              check=lambda v: None if v >= 0 else "must be >= 0 (0 = no white references)")
        rho = ref.get("white_reflectance", float, 0.99, check=lambda v: None if 0 < v <= 1 else "must lie in (0, 1]")
        cfg = ref.get("white_config_deg", list, list(white_cfg))
        if len(cfg) != 4 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in cfg):
            raise ref.error("white_config_deg", f"expected [phi_i, theta_i, phi_o, theta_o] in degrees; got {cfg!r}")
        if not (0 <= cfg[1] <= 90 and 0 <= cfg[3] <= 90):
            raise ref.error("white_config_deg", f"zenith angles must lie in [0, 90] deg; got {cfg!r}")
        white_cfg = (float(cfg[0]), float(cfg[1]), float(cfg[2]), float(cfg[3]))  # four: checked above
        white_mode = ref.get("white_mode", str, None, choices=WHITE_MODES)
        ref.finish()
    scan = _parse_scan(doc.table("scan", None, keys=KEYS["scan"]))
    doc.finish()
    return Campaign(name, sample, seed, grid, isotropic, reciprocal, exposures, repeats, dark_every,
                    white_every, rho, white_cfg, white_mode, str(path), text, design, scan)


def _parse_scan(t: Table | None) -> Scan:
    """``[scan]``; stop-and-go without one (the default, also when written out)."""
    if t is None:
        return Scan()
    mode = t.get("mode", str, "stop-and-go", choices=SCAN_MODES)
    if mode == "stop-and-go":
        for key in ("velocity_deg_s", "max_smear_deg"):
            if t.has(key):
                raise t.error(key, 'applies to mode = "fly"')
        t.finish()
        return Scan()
    if t.has("velocity_deg_s") and t.has("max_smear_deg"):
        raise t.error("max_smear_deg", "give either velocity_deg_s or max_smear_deg, not both")
    velocity = t.get("velocity_deg_s", float, None,
                     check=lambda v: None if 0 < v <= 1000 else "must lie in (0, 1000] deg/s")
    smear = t.get("max_smear_deg", float, DEFAULT_MAX_SMEAR_DEG,
                  check=lambda v: None if 0 < v <= 45 else "must lie in (0, 45] deg")
    t.finish()
    return Scan(mode, velocity, smear)
