"""Materials the benchmarks share: one outside every analytic model family, as a MERL file.

:class:`TwoLobesAndRetro` — kd/π + two Cook–Torrance lobes of different roughness (m 0.08
and 0.4) + a retro-reflective bump exp(−(1 − ωi·ωo)/w) around ωo = ωi: no model of
:mod:`processing.models` has this shape. :func:`merl_sample` tabulates it into a MERL
``.binary`` file (as a measured material comes) and returns the rig ``[sample]`` table that
makes the simulator measure it, read multilinearly between the bins.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from processing.models import CookTorrance


class TwoLobesAndRetro:
    """kd/π + two specular lobes + a retro-reflective bump (module notes)."""

    channels = None

    def __init__(self, sharp=CookTorrance(0.15, 0.35, 0.08, 1.5, geometry="smith"),
                 broad=CookTorrance(0.0, 0.4, 0.4, 1.5, geometry="smith"), retro=0.25, width=0.01):
        self.sharp, self.broad, self.retro, self.width = sharp, broad, retro, width

    def eval(self, wi, wo):
        cos = np.einsum("...i,...i->...", wi, wo)
        return self.sharp.eval(wi, wo) + self.broad.eval(wi, wo) + self.retro * np.exp(-(1.0 - cos) / self.width)

    def __repr__(self):
        return "TwoLobesAndRetro"


def merl_sample(folder: str | Path, seed: int = 1) -> dict:
    """Write ``folder/two-lobes-retro.binary`` (once) and return its rig ``[sample]`` table."""
    from processing.merl import tabulate, write_merl

    path = Path(folder) / "two-lobes-retro.binary"
    if not path.exists():
        write_merl(path, tabulate(TwoLobesAndRetro()))
    # read between the bins: a continuous material, not MERL's nearest-bin steps (which alone
    # differ from the smooth source by ~8 % in the validation metric, mostly at grazing θd)
    return {"model": "MERL", "file": str(path.resolve()), "interpolation": "linear", "seed": seed}
