"""Dependencies point one way, and nothing heavy is imported before it is used.

- Layers, read from the source (every ``import``, also those inside functions, since the
  packages import lazily): processing imports no hardware, drivers no processing, and so on.
- Inside ``acquisition/`` too: every module has a layer (:data:`ACQUISITION_LAYERS`), imports
  only from its own layer or those below, and no modules import each other in a circle.
- No source module imports another's private (underscore) names.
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

#: The layers inside acquisition/, bottom first (docs/ARCHITECTURE.md): a module imports only
#: modules of its own layer or a lower one. A name ending in ".*" is a package's every module.
ACQUISITION_LAYERS = {
    "files and settings": ["acquisition", "acquisition.campaign", "acquisition.designs", "acquisition.designs.base",
                           "acquisition.designs.uniform", "acquisition.designs.half_diff",
                           "acquisition.designs.random_uniform", "acquisition.designs.adaptive",
                           "acquisition.designs.adaptive_model", "acquisition.run", "acquisition.run.journal",
                           "acquisition.run.folder_lock", "acquisition.run.safe_state", "acquisition.products",
                           "acquisition.products.staging", "acquisition.reduction", "acquisition.reduction.executors",
                           "acquisition.study", "acquisition.study.tradeoff_metrics", "acquisition.scans",
                           "acquisition.monitor", "acquisition.monitor.drawing", "acquisition.monitor.page"],
    "the plan": ["acquisition.run.schedule", "acquisition.planner", "acquisition.scans.fly"],
    "the bench and the runner": ["acquisition.run.bench", "acquisition.run.bench_status", "acquisition.run.captures",
                                 "acquisition.run.white", "acquisition.run.runner", "acquisition.scans.flyer",
                                 "acquisition.run.folder"],
    "samples": ["acquisition.reduction.radiometric", "acquisition.reduction.reduce",
                "acquisition.reduction.reduce_pixels", "acquisition.study.fast_study"],
    "staged designs": ["acquisition.designs.adaptive_stages", "acquisition.designs.adaptive_fly",
                       "acquisition.designs.adaptive_fly_model"],
    "methods": ["acquisition.methods"],
    "the run loop": ["acquisition.run.staged", "acquisition.monitor.state", "acquisition.monitor.server"],
    "products and studies": ["acquisition.products.*", "acquisition.study.*"],
    "the command line": ["acquisition.cli", "acquisition.cli.*"],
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


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def acquisition_imports() -> dict[str, set[str]]:
    """Module of acquisition/ -> the modules of acquisition/ it imports (anywhere in it)."""
    modules = {module_name(p): p for p in (ROOT / "acquisition").rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                found.add(target)
                found.update(f"{target}.{a.name}" for a in node.names)
        graph[name] = {m for m in found if m in modules and m != name and not name.startswith(m + ".")}
    return graph


def layer_of(module: str) -> int | None:
    for i, names in enumerate(ACQUISITION_LAYERS.values()):
        for n in names:
            if module == n or (n.endswith(".*") and module.startswith(n[:-1])):
                return i
    return None


def test_acquisition_modules_import_only_their_own_layer_or_below():
    graph = acquisition_imports()
    unplaced = sorted(m for m in graph if layer_of(m) is None)
    assert not unplaced, f"modules with no layer in ACQUISITION_LAYERS: {unplaced}"
    names = list(ACQUISITION_LAYERS)
    upward = sorted(f"{m} ({names[layer_of(m)]}) -> {t} ({names[layer_of(t)]})" for m, ts in graph.items() for t in ts
                    if layer_of(t) > layer_of(m))
    assert not upward, "imports pointing up a layer:\n" + "\n".join(upward)


def test_no_module_imports_another_modules_private_names():
    """A name with a leading underscore is its module's own (ruff's PLC2701 checks imports
    across packages; this one within a package too): shared code is public."""
    found = []
    for room in ("processing", "drivers", "simulator", "calibration", "acquisition"):
        for path in sorted((ROOT / room).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.ImportFrom):
                    found += [f"{path.relative_to(ROOT)}: {node.module or '.'} {a.name}" for a in node.names
                              if a.name.startswith("_") and not a.name.startswith("__")]
    assert not found, "private names imported from another module:\n" + "\n".join(found)


def test_no_import_circle_inside_acquisition():
    graph = acquisition_imports()
    reach = {m: set(ts) for m, ts in graph.items()}
    changed = True
    while changed:  # transitive closure (a few dozen modules)
        changed = False
        for m in reach:
            more = set().union(*(reach[t] for t in reach[m])) - reach[m]
            if more:
                reach[m] |= more
                changed = True
    circles = sorted(m for m in reach if m in reach[m])
    assert not circles, f"modules in an import circle: {circles}"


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
