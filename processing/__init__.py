"""Processing: pure math on directions and BRDFs — models, matrices, factorizations, fits,
file formats, raw decoding. Imports no hardware.

The names below load from their submodules on first use (:mod:`processing.lazy`), so that
``import processing.geometry`` — all the planner needs — does not pull in SciPy; heavy
optional libraries (rawpy, cv2, OpenEXR, matplotlib) are imported only inside the functions
that need them.
"""

from .lazy import export_lazily

export_lazily(__name__, {
    ".models": "CookTorrance Lambert ModifiedPhong Phong directional_albedo",
    ".matrix": "BRDFMatrix CellState brdf_matrix",
    ".factorize": "Factorization factorize",
    ".fit": "FitResult fit_cook_torrance fit_modified_phong",
    ".merl": "MERLBRDF MERLFormatError read_merl write_merl",
    ".isotropic": "IsotropicTable",
    ".scattered": "ScatteredBRDF",
    ".homomorphic": "HomomorphicFactorization homomorphic_factorize",
    ".parametrization": "PARAMETRIZATIONS Parametrization get_parametrization",
    ".representation": "choose_representation",
    ".raw": "RawFormatError RawImage read_raw roi_mean",
    ".rgl_bsdf": "RGLBSDF write_rgl_bsdf",
}, submodules=("geometry", "models"))
