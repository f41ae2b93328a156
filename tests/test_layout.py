"""Every source module has an obvious test file: ``ROOM/[SUB/]NAME.py`` is named by
``tests/ROOM/[SUB/]test_NAME.py``, ``test_NAME_<aspect>.py``, or with its subpackage's name in
front (``tests/drivers/test_dynamixel_bus.py`` names ``drivers/dynamixel/bus.py``).
``benchmarks/house_metrics.py`` prints the same list."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("processing", "drivers", "simulator", "calibration", "acquisition")


def obvious_test_names(path: Path) -> set[str]:
    """The test file stems that would name ``path`` obviously."""
    rel = path.relative_to(ROOT).with_suffix("").parts[1:]
    return {"test_" + "_".join(rel[i:]) for i in range(len(rel))}


def untested(room: str) -> list[str]:
    """The modules of ``room`` no test file names (packages' ``__init__`` and ``__main__`` aside)."""
    stems = [p.stem for p in (ROOT / "tests").rglob("test_*.py")]
    out = []
    for p in sorted((ROOT / room).rglob("*.py")):
        if p.name in ("__init__.py", "__main__.py"):
            continue
        names = obvious_test_names(p)
        if not any(s in names or any(s.startswith(n + "_") for n in names) for s in stems):
            out.append(str(p.relative_to(ROOT)))
    return out


def test_every_source_module_has_an_obvious_test_file():
    missing = [m for room in ROOMS for m in untested(room)]
    assert not missing, "source modules no test file names (add tests/ROOM/test_NAME.py):\n" + "\n".join(missing)
