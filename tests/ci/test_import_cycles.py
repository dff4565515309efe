"""No import cycle among core/, server/ and storage/, lazy imports included
(`.ci/import_cycles.py`); and the check finds the cycles it is meant to find."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[2]


def _load_checker() -> ModuleType:
    # `.ci` is not a package name Python can import, so load the script by path.
    spec = importlib.util.spec_from_file_location(
        "import_cycles", ROOT / ".ci" / "import_cycles.py"
    )
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


checker = _load_checker()


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return tmp_path


def test_the_product_has_no_import_cycle() -> None:
    assert checker.import_cycles(ROOT) == []


def test_a_cycle_hidden_in_a_lazy_import_is_found(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "core/__init__.py": "",
            "core/a.py": "from core.b import g\n",
            "core/b.py": "def g():\n    from core.a import f\n    return f\n",
        },
    )
    assert checker.import_cycles(root, ["core"]) == [["core.a", "core.b"]]


def test_a_cycle_through_a_package_init_is_found(tmp_path: Path) -> None:
    # The issue-17 circle's shape: a module imports a package whose __init__ imports a
    # module that imports the first one back.
    root = _tree(
        tmp_path,
        {
            "core/__init__.py": "",
            "core/learn/__init__.py": "",
            "core/learn/rollout.py": "from core.runner import Loop\n",
            "core/runner/__init__.py": "from core.runner.vehicle import Loop\n",
            "core/runner/vehicle.py": "def start():\n    from core.learn.rollout import reset\n",
        },
    )
    assert checker.import_cycles(root, ["core"]) == [
        ["core.learn.rollout", "core.runner", "core.runner.vehicle"]
    ]


def test_type_checking_imports_and_submodule_imports_are_not_cycles(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {
            "core/__init__.py": "",
            "core/pkg/__init__.py": "from core.pkg.a import f\n",
            "core/pkg/a.py": "from core.pkg import b\n\ndef f():\n    return b\n",
            "core/pkg/b.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n    from core.pkg.a import f\n"
            ),
        },
    )
    assert checker.import_cycles(root, ["core"]) == []
