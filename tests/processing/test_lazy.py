"""Package exports imported on first use (processing.lazy): a package written to a temporary
folder and imported for real, and processing itself."""

import importlib
import itertools
import sys
import types

import pytest

_names = itertools.count()


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A fresh package on disk whose ``__init__`` exports lazily: ``tool`` (a function named like
    its submodule), ``Thing`` and ``VALUE`` from ``.parts``, ``helper`` as a plain submodule.
    Returns (the package's name, the list its submodules append their names to on import)."""
    name = f"lazy_probe_{next(_names)}"
    root = tmp_path / name
    root.mkdir()
    (root / "__init__.py").write_text(
        "from processing.lazy import export_lazily\n"
        "LOADED = []\n"
        "export_lazily(__name__, {'.tool': 'tool', '.parts': 'Thing VALUE'}, submodules=('helper',))\n")
    for sub, body in {"tool": "def tool():\n    return 'the function'\n",
                      "parts": "class Thing:\n    pass\nVALUE = 42\n",
                      "helper": "HELP = 'help'\n"}.items():
        (root / f"{sub}.py").write_text(f"from . import LOADED\nLOADED.append({sub!r})\n{body}")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[mod]


def test_importing_the_package_loads_no_submodule(package):
    pkg = importlib.import_module(package)
    assert pkg.LOADED == []
    assert not [m for m in sys.modules if m.startswith(package + ".")]


def test_a_name_loads_its_submodule_on_first_use_and_only_that_one(package):
    pkg = importlib.import_module(package)
    assert pkg.VALUE == 42
    assert pkg.LOADED == ["parts"]
    assert pkg.Thing is sys.modules[f"{package}.parts"].Thing
    assert pkg.LOADED == ["parts"]  # loaded once
    exec(f"from {package} import Thing as T\nassert T is pkg.Thing", {"pkg": pkg})


def test_a_listed_submodule_is_an_attribute_without_an_import(package):
    pkg = importlib.import_module(package)
    assert isinstance(pkg.helper, types.ModuleType) and pkg.helper.HELP == "help"
    assert pkg.LOADED == ["helper"]


def test_an_unknown_name_is_an_attribute_error_naming_the_package(package):
    pkg = importlib.import_module(package)
    with pytest.raises(AttributeError, match=rf"module '{package}' has no attribute 'nothing'"):
        pkg.nothing  # noqa: B018
    with pytest.raises(ImportError, match="nothing"):
        exec(f"from {package} import nothing")
    assert not hasattr(pkg, "parts")  # a submodule not listed is no attribute until it is imported
    assert pkg.LOADED == []


def test_all_and_dir_list_every_export(package):
    pkg = importlib.import_module(package)
    assert pkg.__all__ == ["Thing", "VALUE", "helper", "tool"]
    assert set(pkg.__all__) <= set(dir(pkg))
    assert pkg.LOADED == []  # listing them loads nothing


def test_a_function_named_like_its_submodule_keeps_winning(package):
    pkg = importlib.import_module(package)
    importlib.import_module(f"{package}.tool")  # binds the submodule on the package, unless refused
    assert pkg.tool() == "the function"
    assert pkg.LOADED == ["tool"]
    pkg.other = 5  # other attributes are set as usual
    assert pkg.other == 5


def test_processing_exports_stay_functions_when_their_submodule_is_imported():
    import processing
    import processing.factorize
    from processing import factorize

    assert callable(processing.factorize) and processing.factorize is factorize
    assert processing.factorize is sys.modules["processing.factorize"].factorize
    assert isinstance(processing.models, types.ModuleType)  # a listed submodule

