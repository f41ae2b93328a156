"""Texture pairs as images and OpenEXR files; a BRDF evaluated from the files alone.

Slides 12.4.2, step 5: the factors g_j (rows of the matrix), h_j (columns) of
:mod:`processing.factorize` — vectors of length N = R², indexed by the sequential cell index
k = R·r1 + r2 of their :class:`~processing.geometry.HemisphereGrid` — are re-sequentialized
into R×R images "φ by θ": **image row = φ index r1, image column = θ index r2** — exactly
``vector.reshape(R, R)``.

What the rows and columns stand for is the matrix's parametrization
(:mod:`processing.parametrization`), recorded with the textures:

- ``standard``: g_j(ωi), h_j(ωo), both on the grid uniform in θ up to the max zenith;
- ``half-diff``: g_j(ωh) on the half-vector grid (θh edges 90°·(k/R)², cells uniform in
  √θh, centres at the midpoints in √θh), h_j(ωd) on the difference-vector grid (uniform
  in θd over [0, 90°]); the max zenith is then the limit on θi and θo, not a grid edge.

File layout (one file per BRDF channel; chosen so that a file is a self-contained,
atomically written unit even when channels were factorized with different J):

- float32 scanline EXR, R×R pixels (width = θ cells, height = φ cells), ZIP compression;
- image channels ``g0, h0, g1, h1, …, g{J−1}, h{J−1}``: the row and column textures of
  each term;
- header attributes ``gonio.*`` (:data:`HEADER_KEYS`, all required on reading), with every
  number whose exact value matters stored as a string (``repr`` of the float64: OpenEXR
  keeps float attributes in 32 bits); ``gonio.image_axes`` and ``gonio.convention`` say in
  words which vectors the images stand for and how they are binned;
- ``gonio.parametrization`` (:data:`OPTIONAL_HEADER_KEYS`): the parametrization's name.
  Files written before it existed lack it and read as "standard". A standard file keeps
  format version 1 (readable by older readers); any other parametrization is written as
  version 2, so that an older reader refuses it instead of taking ωh, ωd textures for ωi,
  ωo ones (a version-2 file must carry the attribute).

One factorization is written to one ``.exr`` file; a channel stack (a sequence of
factorizations) to a directory with one ``<channel>.exr`` per channel.

Reconstruction (:class:`TextureBRDF`): each pair (ωi, ωo) is mapped to its (row vector,
column vector) by the parametrization's ``from_pairs`` (the identity for "standard"); the
row textures are looked up on the row grid, the column textures on the column grid, and
f_r = Σ_j g_j(row) h_j(column). The lookup works from the grid itself (its resolution,
max zenith and θ spacing), in the grid's own cell coordinate — θ/θmax·R ("uniform") or
√(θ/θmax)·R ("sqrt"): cell r2 spans [r2, r2 + 1) and its centre sits at r2 + ½.

- ``interpolation="nearest"`` uses the value of the cell containing each vector: it
  reproduces g @ h.T exactly at every cell pair, matrix-like (also at a pair whose cell
  pair is structurally empty: the textures' value there, whatever the fit left).
- ``"bilinear"`` interpolates the textures between cell centres, linearly in φ (periodic)
  and in the grid's own θ coordinate (√θ on a sqrt-spaced grid, so that the weights are
  those of the grid's spacing), θ clamped to the first and last centres. Where a
  parametrization has structurally empty cell pairs (half-diff), only the stencil's cell
  pairs inside the domain are weighted, the weights renormalized (the textures are not
  fitted there, or fitted to the BRDF's extension by 0); where no pair of positive weight
  is inside (a pair of the domain at large θh and θd, where the cells are coarse against
  the domain's edge) the plain weights stand: the textures' values there, as "nearest"
  has them.

Directions at or below the horizon give 0 (as :mod:`processing.models`); above it but
beyond the max zenith, NaN (never measured); NaN directions give NaN (NaN wins).

OpenEXR (the ``exr`` extra) is imported inside the functions that need it, so importing
:mod:`processing` never loads it.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np
import numpy.typing as npt

from .files import atomic_path
from .geometry import (
    HemisphereGrid,
    as_directions,
    vector_to_spherical,
    zenith_limit_deg,
    zenith_limit_rad,
)
from .parametrization import PARAMETRIZATIONS, Parametrization, get_parametrization

if TYPE_CHECKING:
    from .factorize import Factorization

#: A grid lookup: cells (..., K) and their weights (..., K) (:meth:`HemisphereGrid.lookup`).
Lookup = tuple[np.ndarray, np.ndarray]

__all__ = ["TextureSet", "TextureBRDF", "texture_set", "write_textures", "read_textures", "to_images", "from_images",
           "theta_coordinate", "INDEXING", "HEADER_KEYS", "OPTIONAL_HEADER_KEYS"]

log = logging.getLogger(__name__)

FORMAT = "gonio-brdf-textures"
#: Format version of a standard-parametrization file (unchanged since version 1: older readers take it).
FORMAT_VERSION = "1"
#: Format version of a file in any other parametrization: older readers refuse it.
FORMAT_VERSION_PARAMETRIZED = "2"
INDEXING = "k = R*r1 + r2 (r1 phi, r2 theta)"
IMAGE_AXES = "image rows = phi index r1, columns = theta index r2 (0-based cell centres)"
CONVENTION = "f_r(wi, wo) = sum_j g_j(wi) h_j(wo); g_j = sqrt(sigma_j) u_j, h_j = sqrt(sigma_j) v_j"

#: Header attributes written and required on reading (all prefixed "gonio.").
HEADER_KEYS = ("format", "format_version", "resolution", "terms", "indexing", "image_axes", "convention",
               "max_zenith_deg", "sigma", "method", "source", "channel", "channel_index", "channel_count",
               "domain", "epsilon", "relative_error")
#: Header attributes written, optional on reading (older files lack them): key → value when absent.
OPTIONAL_HEADER_KEYS = {"parametrization": "standard"}

#: Slack on the zenith limit of a direction (relative): a direction computed to lie on the
#: limit (rounding) is inside, as in :meth:`processing.geometry.HemisphereGrid.cell_of`.
_ZENITH_RTOL = 1e-12


def _ascii(label: str) -> str:
    return label.replace("ω", "w")


def _grid_text(grid: HemisphereGrid) -> str:
    zmax = repr(float(np.degrees(grid.max_zenith)))
    if grid.spacing == "sqrt":
        return (f"theta edges {zmax} deg * (k/R)^2 (cells uniform in sqrt(theta), centres at the sqrt midpoints), "
                "phi uniform over [0, 360) deg")
    return f"theta uniform over [0, {zmax}] deg, phi uniform over [0, 360) deg"


def _header_texts(p: Parametrization, resolution: int, max_zenith_deg: float, log_domain: bool) -> tuple[str, str]:
    """(gonio.image_axes, gonio.convention) of a file in parametrization ``p``."""
    log_text = "; f_r = exp(sum) - epsilon" if log_domain else ""
    if p.name == "standard":  # the texts of version 1, unchanged
        return IMAGE_AXES, CONVENTION + log_text
    rg, cg = p.grids(resolution, max_zenith_deg)
    r, c = _ascii(p.row_label), _ascii(p.col_label)
    axes = f"{IMAGE_AXES}; g on the {r} grid: {_grid_text(rg)}; h on the {c} grid: {_grid_text(cg)}"
    convention = (f"f_r(wi, wo) = sum_j g_j({r}) h_j({c}) with ({r}, {c}) the {p.name} vectors of (wi, wo)"
                  f"{' (wh = half vector, wd = wi in the frame whose pole is wh)' if p.name == 'half-diff' else ''}; "
                  f"g_j = sqrt(sigma_j) u_j, h_j = sqrt(sigma_j) v_j; wi, wo within {float(max_zenith_deg)!r} deg"
                  f"{log_text}")
    return axes, convention


def to_images(factor: npt.ArrayLike, resolution: int) -> np.ndarray:
    """Factor columns (N, J) → images (J, R, R), row = φ index r1, column = θ index r2."""
    f = np.asarray(factor)
    R = int(resolution)
    if f.ndim != 2 or f.shape[0] != R * R:
        raise ValueError(f"to_images: expected a factor of shape (N = R² = {R * R}, J), got {f.shape}")
    return np.ascontiguousarray(f.T.reshape(f.shape[1], R, R))


def from_images(images: npt.ArrayLike) -> np.ndarray:
    """Inverse of :func:`to_images`: images (J, R, R) → factor (N, J)."""
    im = np.asarray(images)
    if im.ndim != 3 or im.shape[1] != im.shape[2]:
        raise ValueError(f"from_images: expected images of shape (J, R, R), got {im.shape}")
    return im.reshape(im.shape[0], -1).T


@dataclass(frozen=True, eq=False)
class TextureSet:
    """The textures of one BRDF channel, as read back from a file.

    Attributes
    ----------
    g, h : ndarray (N, J) float64
        The stored float32 factors, widened: row textures (ωi, or ωh in "half-diff") and
        column textures (ωo, or ωd).
    sigma : ndarray (J,)
        σ_j (exact, from the header string).
    resolution : int
    max_zenith_deg : float
    method, source, channel : str
    channel_index, channel_count : int
    domain : {"linear", "log"}
    epsilon : float
    relative_error : float
        Of the factorization that was written (against its float64 factors).
    path : Path or None
    parametrization : str
        What rows and columns stand for (:mod:`processing.parametrization`); "standard"
        for files written before it was recorded.
    """

    g: np.ndarray
    h: np.ndarray
    sigma: np.ndarray
    resolution: int
    max_zenith_deg: float
    method: str
    source: str
    channel: str
    channel_index: int
    channel_count: int
    domain: str
    epsilon: float
    relative_error: float
    path: Path | None = None
    parametrization: str = "standard"

    @property
    def terms(self) -> int:
        return self.g.shape[1]

    @property
    def grids(self) -> tuple[HemisphereGrid, HemisphereGrid]:
        """(row grid, column grid) of the textures."""
        return get_parametrization(self.parametrization).grids(self.resolution, self.max_zenith_deg)

    def matrix(self) -> np.ndarray:
        """M̂ (N, N) [1/sr] in the linear domain."""
        m = self.g @ self.h.T
        return np.exp(np.minimum(m, 700.0)) - self.epsilon if self.domain == "log" else m


def texture_set(fac: Factorization, *, max_zenith_deg: float = 90.0,
                parametrization: str | Parametrization = "standard", channel: str = "Y",
                what: str = "texture_set") -> TextureSet:
    """The textures of a factorization exactly as :func:`write_textures` stores them and
    :func:`read_textures` reads them back (float32 factors, widened), without a file: what
    an error of "the textures" is computed on, so that the figure is the file's.

    ValueError when the factors are not (N, J) with N = R², or not finite in float32."""
    n, j = fac.g.shape
    R = int(round(np.sqrt(n)))
    if R * R != n or fac.h.shape != (n, j):
        raise ValueError(f"{what}: factors g {fac.g.shape}, h {fac.h.shape}; "
                         "expected both (N, J) with N = R² (a square hemisphere grid)")
    stored = {}
    for name, factor in (("g", fac.g), ("h", fac.h)):
        f32 = np.asarray(factor, dtype=np.float32)
        if not np.isfinite(f32).all():
            raise ValueError(f"{what}: factor {name} is not finite in float32 "
                             f"(max |value| {np.nanmax(np.abs(factor)):.3g}; float32 ends at 3.4e38)")
        stored[name] = f32.astype(np.float64)
    return TextureSet(stored["g"], stored["h"], np.asarray(fac.singular_values, dtype=np.float64).ravel(), R,
                      float(max_zenith_deg), str(fac.method), "", str(channel), 0, 1, str(fac.domain),
                      float(fac.epsilon), float(fac.relative_error), None,
                      parametrization=get_parametrization(parametrization).name)


def write_textures(target: str | os.PathLike[str], factors: Factorization | Sequence[Factorization], *,
                   max_zenith_deg: float = 90.0, source: str = "", channels: Sequence[str] | None = None,
                   parametrization: str | Parametrization = "standard") -> list[Path]:
    """Write texture pairs as float32 OpenEXR files, atomically (temp file, fsync, rename).

    Parameters
    ----------
    target : str or Path
        For one factorization: the file (``.exr``). For a sequence: a directory (created if
        needed) that receives ``<channel>.exr`` per channel.
    factors : Factorization or sequence of Factorization
        From :func:`processing.factorize.factorize`; N must be a square R².
    max_zenith_deg : float
        The zenith limit [deg] of the matrix (the factorization does not know its grid): the
        grid's upper θ edge in "standard", the limit on θi and θo in "half-diff".
    source : str
        Free text: where the matrix came from (model repr, measurement id).
    channels : sequence of str, optional
        Channel names; default "Y" for one factorization, "R", "G", "B" for three, else
        "c0", "c1", ….
    parametrization : str or Parametrization
        What the matrix's rows and columns stood for (:mod:`processing.parametrization`),
        recorded as ``gonio.parametrization``.

    Returns
    -------
    list of Path
        The files written.
    """
    import OpenEXR

    given: Any = factors  # one Factorization (it has g), or a sequence of them
    single = hasattr(given, "g")
    facs: list[Factorization] = [given] if single else list(given)
    if not facs:
        raise ValueError("write_textures: no factorization given")
    if channels is None:
        channels = ["Y"] if single else (["R", "G", "B"] if len(facs) == 3 else [f"c{i}" for i in range(len(facs))])
    channels = [str(c) for c in channels]
    if len(channels) != len(facs) or len(set(channels)) != len(channels):
        raise ValueError(f"write_textures: need {len(facs)} distinct channel names, got {channels!r}")
    bad = [c for c in channels if not c or "/" in c or c.startswith(".")]
    if bad:
        raise ValueError(f"write_textures: channel names must be plain file stems, got {bad!r}")
    zenith_limit_deg(max_zenith_deg, "BRDF matrix")
    target = Path(target)
    try:
        par = get_parametrization(parametrization)
    except ValueError as e:
        raise ValueError(f"write_textures: {str(target)!r}: {e}") from None
    if single:
        if target.suffix.lower() != ".exr":
            raise ValueError(f"write_textures: one factorization goes to an .exr file, got {str(target)!r}")
        paths = [target]
    else:
        target.mkdir(parents=True, exist_ok=True)
        paths = [target / f"{c}.exr" for c in channels]
    written = []
    for idx, (fac, channel, path) in enumerate(zip(facs, channels, paths)):
        stored = texture_set(fac, max_zenith_deg=max_zenith_deg, parametrization=par, channel=channel,
                             what=f"write_textures: channel {channel!r}")
        R, j = stored.resolution, stored.terms
        pixels = {}
        for name, factor in (("g", stored.g), ("h", stored.h)):
            for t, img in enumerate(to_images(factor.astype(np.float32), R)):  # exact: the values are float32's
                pixels[f"{name}{t}"] = img
        axes, convention = _header_texts(par, R, max_zenith_deg, fac.domain == "log")
        header = {
            "compression": OpenEXR.ZIP_COMPRESSION,
            "type": OpenEXR.scanlineimage,
            "gonio.format": FORMAT,
            "gonio.format_version": FORMAT_VERSION if par.name == "standard" else FORMAT_VERSION_PARAMETRIZED,
            "gonio.parametrization": par.name,
            "gonio.resolution": R,
            "gonio.terms": j,
            "gonio.indexing": INDEXING,
            "gonio.image_axes": axes,
            "gonio.convention": convention,
            "gonio.max_zenith_deg": repr(float(max_zenith_deg)),
            "gonio.sigma": " ".join(repr(float(s)) for s in fac.singular_values),
            "gonio.method": str(fac.method),
            "gonio.source": str(source),
            "gonio.channel": channel,
            "gonio.channel_index": idx,
            "gonio.channel_count": len(facs),
            "gonio.domain": str(fac.domain),
            "gonio.epsilon": repr(float(fac.epsilon)),
            "gonio.relative_error": repr(float(fac.relative_error)),
        }
        with atomic_path(path, suffix=".tmp.exr") as tmp:
            OpenEXR.File(header, pixels).write(str(tmp))
        log.info("write_textures: %s: R=%d, J=%d, channel %s, %s", path, R, j, channel, par.name)
        written.append(path)
    return written


def read_textures(path_or_dir: str | os.PathLike[str]) -> TextureSet | tuple[TextureSet, ...]:
    """Read texture files written by :func:`write_textures`.

    Parameters
    ----------
    path_or_dir : str or Path
        One ``.exr`` file, or a directory of per-channel files.

    Returns
    -------
    TextureSet (for a file) or tuple of TextureSet in channel order (for a directory).

    Raises
    ------
    ValueError
        A file lacking a required ``gonio.*`` attribute or an image channel, with wrong
        shapes or an unknown parametrization, or a directory whose files disagree (grid,
        domain, parametrization) or are incomplete (naming the file and the key).
    """
    p = Path(path_or_dir)
    if p.is_dir():
        sets = [_read_one(f) for f in sorted(p.glob("*.exr"))]
        if not sets:
            raise ValueError(f"read_textures: no .exr files in {str(p)!r}")
        sets.sort(key=lambda s: s.channel_index)
        first = sets[0]
        indices = [s.channel_index for s in sets]
        if indices != list(range(first.channel_count)) or any(s.channel_count != first.channel_count for s in sets):
            raise ValueError(f"read_textures: {str(p)!r} holds channel indices {indices}; expected "
                             f"0..{first.channel_count - 1} (one file per channel)")
        key = lambda t: (t.resolution, t.max_zenith_deg, t.domain, t.parametrization)  # noqa: E731
        for s in sets[1:]:
            if key(s) != key(first):
                raise ValueError(f"read_textures: {s.path} has resolution/max_zenith_deg/domain/parametrization "
                                 f"{key(s)}, {first.path} has {key(first)}; expected one grid and one parametrization")
        return tuple(sets)
    return _read_one(p)


def _read_one(path: Path) -> TextureSet:
    import OpenEXR

    if not path.is_file():
        raise FileNotFoundError(f"read_textures: no such file {str(path)!r}")
    # Copy everything out inside the with: leaving it clears the header dict of the File.
    with OpenEXR.File(str(path), separate_channels=True) as f:
        header = {k: v for k, v in f.header().items() if k.startswith("gonio.")}
        pixels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    meta = {}
    for key in HEADER_KEYS:
        if f"gonio.{key}" not in header:
            raise ValueError(f"read_textures: {path}: header attribute gonio.{key} is missing; expected a file "
                             "written by processing.textures.write_textures")
        meta[key] = header[f"gonio.{key}"]
    versions = (FORMAT_VERSION, FORMAT_VERSION_PARAMETRIZED)
    if meta["format"] != FORMAT or meta["format_version"] not in versions:
        raise ValueError(f"read_textures: {path}: format {meta['format']!r} version {meta['format_version']!r}; "
                         f"expected {FORMAT!r} version {' or '.join(map(repr, versions))}")
    if meta["format_version"] == FORMAT_VERSION_PARAMETRIZED and "gonio.parametrization" not in header:
        raise ValueError(f"read_textures: {path}: header attribute gonio.parametrization is missing; a version "
                         f"{FORMAT_VERSION_PARAMETRIZED!r} file must name its parametrization")
    for key, default in OPTIONAL_HEADER_KEYS.items():
        meta[key] = header.get(f"gonio.{key}", default)
    if meta["parametrization"] not in PARAMETRIZATIONS:
        raise ValueError(f"read_textures: {path}: gonio.parametrization {meta['parametrization']!r} is unknown; "
                         f"expected one of {', '.join(map(repr, PARAMETRIZATIONS))}")
    R, J = int(meta["resolution"]), int(meta["terms"])
    try:
        sigma = np.array([float(s) for s in meta["sigma"].split()])
        zmax, eps, err = float(meta["max_zenith_deg"]), float(meta["epsilon"]), float(meta["relative_error"])
    except (AttributeError, ValueError) as e:
        raise ValueError(f"read_textures: {path}: unreadable number in a gonio.* attribute ({e})") from None
    if sigma.shape != (J,) or meta["domain"] not in ("linear", "log"):
        raise ValueError(f"read_textures: {path}: gonio.sigma has {sigma.size} values for {J} terms, domain "
                         f"{meta['domain']!r}; expected {J} values and 'linear' or 'log'")
    images = {}
    for name in ("g", "h"):
        imgs = []
        for t in range(J):
            ch = pixels.get(f"{name}{t}")
            if ch is None or ch.shape != (R, R):
                raise ValueError(f"read_textures: {path}: image channel {name}{t} is "
                                 f"{'missing' if ch is None else f'of shape {ch.shape}'}; expected {R}×{R}")
            imgs.append(ch.astype(np.float64))
        images[name] = from_images(np.stack(imgs)) if J else np.zeros((R * R, 0))
    return TextureSet(images["g"], images["h"], sigma, R, zmax, str(meta["method"]), str(meta["source"]),
                      str(meta["channel"]), int(meta["channel_index"]), int(meta["channel_count"]),
                      str(meta["domain"]), eps, err, path, parametrization=str(meta["parametrization"]))


class TextureBRDF:
    """f_r(ωi → ωo) from texture files alone: Σ_j g_j(row) h_j(column) (or exp(Σ) − ε).

    (row, column) = (ωi, ωo) in "standard", (ωh, ωd) in "half-diff" (module notes).

    Parameters
    ----------
    textures : TextureSet or sequence of TextureSet
        One per channel (a sequence adds a trailing channel axis to :meth:`eval`, like the
        RGB parameters of :mod:`processing.models`). All must share one grid (resolution,
        max zenith) and one parametrization.
    interpolation : {"nearest", "bilinear"}
        See the module notes.
    """

    def __init__(self, textures: TextureSet | Sequence[TextureSet], interpolation: str = "nearest") -> None:
        if interpolation not in ("nearest", "bilinear"):
            raise ValueError(f"TextureBRDF: interpolation must be 'nearest' or 'bilinear', got {interpolation!r}")
        self.channels = None if isinstance(textures, TextureSet) else len(textures)
        self.sets = (textures,) if isinstance(textures, TextureSet) else tuple(textures)
        if not self.sets:
            raise ValueError("TextureBRDF: no texture set given")
        first = self.sets[0]
        key = lambda t: (t.resolution, t.max_zenith_deg, t.parametrization)  # noqa: E731
        if any(key(s) != key(first) for s in self.sets):
            raise ValueError("TextureBRDF: all channels must share one grid and one parametrization (resolution, "
                             f"max_zenith_deg, parametrization); got {sorted(set(map(key, self.sets)), key=repr)}")
        self.parametrization = get_parametrization(first.parametrization)
        self.row_grid, self.col_grid = self.parametrization.grids(first.resolution, first.max_zenith_deg)
        self.grid = self.row_grid  # (in "standard" rows and columns share it)
        z = float(first.max_zenith_deg)
        self.zenith_limit = zenith_limit_rad(z)  #: on θi and θo [rad]
        self.interpolation = interpolation

    @classmethod
    def from_files(cls, path_or_dir: str | os.PathLike[str], interpolation: str = "nearest") -> "TextureBRDF":
        return cls(read_textures(path_or_dir), interpolation)

    def __repr__(self) -> str:
        s = self.sets[0]
        return (f"TextureBRDF(R={s.resolution}, {self.parametrization.name}, "
                f"channels={[t.channel for t in self.sets]}, "
                f"terms={[t.terms for t in self.sets]}, {self.interpolation})")

    def eval(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> np.ndarray:
        """f_r [1/sr] for unit directions (..., 3) broadcast against each other; (...) or (..., C)."""
        (rc, rw), (cc, cw), pair_w, valid, below, shape = self._stencils(wi, wo)
        out = []
        for s in self.sets:
            if pair_w is None:  # separable: interpolate g_j(row) and h_j(column), then sum the products
                gi = np.einsum("...c,...cj->...j", rw, s.g[rc])  # (..., J)
                ho = np.einsum("...c,...cj->...j", cw, s.h[cc])
                f = np.einsum("...j,...j->...", gi, ho)
            else:  # weights on the stencil's cell pairs (some dropped: outside the domain)
                f = np.einsum("...ab,...aj,...bj->...", pair_w, s.g[rc], s.h[cc])
            if s.domain == "log":
                f = np.exp(np.minimum(f, 700.0)) - s.epsilon
            out.append(np.broadcast_to(f, shape))
        f = np.stack(out, axis=-1) if self.channels is not None else out[0]
        c = (lambda a: a[..., None]) if self.channels is not None else (lambda a: a)
        return np.where(c(valid), f, np.where(c(below), 0.0, np.nan))

    def stencil(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The cell pairs :meth:`eval` combines for each pair of directions, and their weights.

        Returns
        -------
        rows, cols : ndarray (..., K) int64
            Row and column cell indices (K = 1 for "nearest", 4 for "bilinear").
        weights : ndarray (..., K, K)
            Weight of cell pair (rows[a], cols[b]); they sum to 1. f_r is
            Σ_ab weights[a, b] · (g @ h.T)[rows[a], cols[b]] (before exp in the log domain)
            where the pair is valid (see the module notes for the rest).
        """
        (rc, rw), (cc, cw), pair_w, _, _, shape = self._stencils(wi, wo)
        if pair_w is None:
            pair_w = rw[..., :, None] * cw[..., None, :]
        k = rc.shape[-1]
        return (np.broadcast_to(rc, shape + (k,)), np.broadcast_to(cc, shape + (k,)),
                np.broadcast_to(pair_w, shape + (k, k)))

    def _stencils(self, wi: npt.ArrayLike, wo: npt.ArrayLike) -> tuple[Lookup, Lookup, np.ndarray | None, np.ndarray,
                                                                      np.ndarray, tuple[int, ...]]:
        """(row cells, weights), (column cells, weights), pair weights or None (separable),
        valid and below-horizon masks, broadcast shape."""
        wi = as_directions(wi, "TextureBRDF.eval wi", dtype=np.float64)
        wo = as_directions(wo, "TextureBRDF.eval wo", dtype=np.float64)
        shape = np.broadcast_shapes(wi.shape[:-1], wo.shape[:-1])
        nan_i, nan_o = np.isnan(wi).any(axis=-1), np.isnan(wo).any(axis=-1)
        pole = np.array([0.0, 0.0, 1.0])
        wi = np.where(nan_i[..., None], pole, wi)  # harmless stand-ins; NaN is put back by the masks
        wo = np.where(nan_o[..., None], pole, wo)
        finite = ~(nan_i | nan_o)
        below = finite & ((wi[..., 2] <= 0) | (wo[..., 2] <= 0))
        limit = self.zenith_limit * (1 + _ZENITH_RTOL)
        valid = finite & ~below & (vector_to_spherical(wi)[0] <= limit) & (vector_to_spherical(wo)[0] <= limit)
        p = self.parametrization
        # "standard" maps (ωi, ωo) to themselves: keep them unbroadcast (an (N, 1) × (1, N) call
        # then looks up N directions twice, not N² pairs)
        rv, cv = (wi, wo) if p.name == "standard" else p.from_pairs(wi, wo)
        row, col = self.row_grid.lookup(rv, self.interpolation), self.col_grid.lookup(cv, self.interpolation)
        pair_w = None
        if self.interpolation == "bilinear" and p.name != "standard":
            pair_w = self._domain_weights(p, row, col)
        return row, col, pair_w, np.broadcast_to(valid, shape), np.broadcast_to(below, shape), shape

    def _domain_weights(self, p: Parametrization, row: Lookup, col: Lookup) -> np.ndarray:
        """Bilinear weights of the stencil's cell pairs, zero where a pair is structurally
        empty (its centre's ωi or ωo beyond the zenith limit or below the horizon, as
        :meth:`Parametrization.valid`), renormalized; the plain weights where no pair of
        positive weight is inside."""
        (rc, rw), (cc, cw) = row, col
        w = rw[..., :, None] * cw[..., None, :]
        ci, co = p.to_pairs(self.row_grid.directions(rc)[..., :, None, :],
                            self.col_grid.directions(cc)[..., None, :, :])
        limit = self.zenith_limit * (1 + _ZENITH_RTOL)
        inside = ((ci[..., 2] > 0) & (co[..., 2] > 0) & (vector_to_spherical(ci)[0] <= limit)
                  & (vector_to_spherical(co)[0] <= limit))
        wd = np.where(inside, w, 0.0)
        total = wd.sum(axis=(-2, -1), keepdims=True)
        return np.where(total > 0, wd / np.where(total > 0, total, 1.0), w)


def theta_coordinate(grid: HemisphereGrid, theta: npt.ArrayLike) -> np.ndarray:
    """The grid's own continuous θ cell coordinate (:meth:`HemisphereGrid.theta_coordinate`)."""
    return grid.theta_coordinate(theta)
