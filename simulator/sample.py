"""The simulated sample: a rig's ``[sample]`` table -> a BRDF model and a seed.

```toml
[sample]
model = "CookTorrance"          # Lambert, Phong, ModifiedPhong, CookTorrance — or "MERL" with file = "x.binary"
                                # (and interpolation = "nearest", MERL's own lookup, or "linear" between bins)
kd = [0.1, 0.2, 0.3]            # the model's own parameters; arrays are channels (RGB)
ks = 0.5
roughness = 0.1
ior = 0.2                       # for fresnel = "conductor": ior + i·ior_imag
ior_imag = 3.0
fresnel = "conductor"
seed = 1                        # seeds the sensors' noise
```
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from drivers.config import ConfigError, did_you_mean
from processing import models

#: The models a [sample] table may name.
SAMPLE_MODELS = {"Lambert": models.Lambert, "Phong": models.Phong, "ModifiedPhong": models.ModifiedPhong,
                 "CookTorrance": models.CookTorrance}


@dataclass(frozen=True)
class Sample:
    model: models.BRDF
    seed: int = 0
    description: str = ""


def sample_from_table(table: Mapping[str, Any] | None, path: str = "<rig>") -> Sample:
    """Build the sample; a missing table gives a mid-grey Lambertian (the simulated default)."""
    if table is None:
        return Sample(models.Lambert(0.5), 0, "default: Lambert(0.5)")
    table = dict(table)
    name = table.pop("model", None)
    if name == "MERL":
        return _merl_sample(table, path)
    if name not in SAMPLE_MODELS:
        raise ConfigError(path, "sample.model", f"expected one of {', '.join(SAMPLE_MODELS)}, MERL; got {name!r}")
    seed = table.pop("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(path, "sample.seed", f"expected an integer >= 0; got {seed!r}")
    cls = SAMPLE_MODELS[name]
    if "ior_imag" in table:
        imag = table.pop("ior_imag")
        try:
            table["ior"] = np.asarray(table.get("ior", 1.0), dtype=float) + 1j * np.asarray(imag, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(path, "sample.ior_imag",
                              f"expected a number or an array of numbers; got {imag!r}") from None
    params = inspect.signature(cls).parameters
    for key in table:
        if key not in params:
            raise ConfigError(path, f"sample.{key}",
                              f"is not a parameter of {name}{did_you_mean(key, [*params, 'seed'])} "
                              f"(parameters: {', '.join(params)}, seed)")
    missing = [p for p, spec in params.items() if spec.default is inspect.Parameter.empty and p not in table]
    if missing:
        raise ConfigError(path, f"sample.{missing[0]}", f"is required by {name}")
    try:
        model = cls(**table)
    except ValueError as exc:
        raise ConfigError(path, "sample", str(exc)) from None
    return Sample(model, seed, repr(model))


def _merl_sample(table: dict, path: str) -> Sample:
    """A measured MERL ``.binary`` BRDF (``file`` relative to the rig file)."""
    from pathlib import Path

    from processing.merl import MERLFormatError, read_merl

    file = table.pop("file", None)
    seed = table.pop("seed", 0)
    interpolation = table.pop("interpolation", "nearest")
    if not isinstance(file, str):
        raise ConfigError(path, "sample.file", f"expected the path of a MERL .binary file; got {file!r}")
    if interpolation not in ("nearest", "linear"):
        raise ConfigError(path, "sample.interpolation", f'expected "nearest" (MERL\'s lookup) or "linear" (between '
                                                         f'bins); got {interpolation!r}')
    if table:
        raise ConfigError(path, f"sample.{next(iter(table))}",
                          "is not a key of a MERL sample (keys: model, file, interpolation, seed)")
    full = Path(file) if Path(file).is_absolute() else Path(path).parent / file
    try:
        model: models.BRDF = read_merl(full, invalid="zero")
    except (OSError, MERLFormatError) as exc:
        raise ConfigError(path, "sample.file", str(exc)) from None
    if interpolation == "linear":  # a continuous material: multilinear between the bin centres
        from processing.isotropic import IsotropicTable

        model = IsotropicTable.from_merl(model, "linear")
    return Sample(model, int(seed),
                  f"MERL {full.name}" + (" (linear between bins)" if interpolation == "linear" else ""))
