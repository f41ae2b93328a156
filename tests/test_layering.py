"""Dependencies point one way, and nothing heavy is imported before it is used.

- Layers, read from the source (every ``import``, also those inside functions, since the
  packages import lazily): processing imports no hardware, drivers no processing, and so on.
- Start-up, measured in a fresh interpreter: importing a package, ``gonio --help`` and
  ``gonio status --rig`` on a real bench load none of the heavy libraries.
"""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: package -> the top-level modules none of its files may import, anywhere.
LAYERS = {
    "processing": ["drivers", "simulator", "acquisition", "calibration", "serial", "dynamixel_sdk"],
    "drivers": ["processing", "simulator", "acquisition", "calibration"],
    "simulator": ["acquisition", "calibration"],
    "calibration": ["acquisition"],
}

HEAVY = ["scipy", "cv2", "rawpy", "OpenEXR", "matplotlib", "dask"]

#: module -> what importing it must not load.
AT_IMPORT = {
    "processing": ["numpy"] + HEAVY,
    "processing.geometry": HEAVY,
    "drivers": ["numpy"] + HEAVY,
    "drivers.rig": ["numpy"] + HEAVY,
    "calibration": ["numpy"] + HEAVY,
    "acquisition": ["numpy"] + HEAVY,
    "acquisition.cli": ["numpy"] + HEAVY,
    # the command modules ``gonio status`` and ``gonio plan/run`` load before anything is measured
    "acquisition.cli.manual": ["numpy"] + HEAVY,
    "acquisition.cli.campaign": ["numpy"] + HEAVY,
    # the page's server: standard library only (its plots are written by hand)
    "acquisition.monitor.server": ["numpy"] + HEAVY,
    "acquisition.monitor.state": ["numpy"] + HEAVY,
    "acquisition.cli.monitor": ["numpy"] + HEAVY,
}


def imported_modules(path: Path, package: str) -> set[str]:
    """Top-level names of every module ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            names.add(package if node.level else (node.module or "").split(".")[0])
    return names


@pytest.mark.parametrize("package", LAYERS)
def test_imports_point_one_way(package):
    bad = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        wrong = imported_modules(path, package) & set(LAYERS[package])
        if wrong:
            bad[str(path.relative_to(ROOT))] = sorted(wrong)
    assert not bad, f"{package} imports what it must not: {bad}"


def loaded_after(code: str) -> set[str]:
    probe = f"import sys\n{code}\nprint(' '.join(sorted({{m.split('.')[0] for m in sys.modules}})))\n"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return set(out.split())


@pytest.mark.parametrize("module", AT_IMPORT)
def test_importing_loads_nothing_heavy(module):
    loaded = loaded_after(f"import {module}") & set(AT_IMPORT[module])
    assert not loaded, f"importing {module} loaded {sorted(loaded)}"


def test_gonio_help_loads_no_numpy_and_nothing_heavy():
    code = ("from acquisition.cli import main\n"
            "import contextlib, io\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['--help']) == 0\n")
    loaded = loaded_after(code) & {"numpy", *HEAVY}
    assert not loaded, f"gonio --help loaded {sorted(loaded)}"


def test_gonio_status_on_a_real_bench_loads_no_numpy_and_nothing_heavy(tmp_path):
    from drivers.rig import dump_rig, load_rig
    from simulator.emulators.bench import EmulatedBench

    with EmulatedBench(load_rig(ROOT / "examples" / "bench_rig.toml")) as bench:
        rig = tmp_path / "emulated.toml"
        rig.write_text(dump_rig(bench.rig))
        code = ("from acquisition.cli import main\n"
                "import contextlib, io\n"
                "out = io.StringIO()\n"
                "with contextlib.redirect_stdout(out):\n"
                f"    code = main(['status', '--rig', {str(rig)!r}])\n"
                "assert code == 0 and 'KEITHLEY' in out.getvalue(), (code, out.getvalue())\n")
        loaded = loaded_after(code) & {"numpy", *HEAVY}
    assert not loaded, f"gonio status --rig loaded {sorted(loaded)}"
