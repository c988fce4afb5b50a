"""The numerical core (grindforce.control, grindforce.sysid) imports numpy/scipy/pydantic only.

Each core package and every one of its submodules is imported in a fresh interpreter,
which then reports any web, database, robot-I/O or plotting module that came along.
(Standard-library modules such as ``socket`` are not checked: numpy, scipy and pydantic
import some of them themselves.)
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BACKEND = Path(__file__).resolve().parents[1] / "backend"

CORE_PACKAGES = ["grindforce.control", "grindforce.sysid"]

FORBIDDEN = [
    "fastapi", "starlette", "sqlalchemy", "alembic", "viser", "uvicorn", "websockets", "serial",
    "httpx", "httpcore", "requests", "urllib3", "aiohttp", "sqlite3", "_sqlite3", "matplotlib",
    # the product's own shells around the core
    "grindforce.api", "grindforce.store", "grindforce.loop", "grindforce.cell", "grindforce.viz",
    "grindforce.cli", "grindforce.commands", "grindforce.plots",
]

PROBE = r"""
import importlib, json, pkgutil, sys
forbidden = json.loads(sys.argv[2])
root = importlib.import_module(sys.argv[1])
names = [root.__name__]
if hasattr(root, "__path__"):
    names += [m.name for m in pkgutil.walk_packages(root.__path__, root.__name__ + ".")]
for name in names:
    importlib.import_module(name)
found = sorted(m for m in sys.modules if any(m == f or m.startswith(f + ".") for f in forbidden))
print(json.dumps({"imported": names, "forbidden": found}))
"""


def probe(package: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    proc = subprocess.run([sys.executable, "-c", PROBE, package, json.dumps(FORBIDDEN)], capture_output=True,
                          text=True, env=env, timeout=120, cwd=BACKEND)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def _exists(package: str) -> bool:
    sys.path.insert(0, str(BACKEND))
    try:
        return importlib.util.find_spec(package) is not None
    except ModuleNotFoundError:
        return False
    finally:
        sys.path.remove(str(BACKEND))


@pytest.mark.parametrize("package", [p for p in CORE_PACKAGES if _exists(p)])
def test_core_package_imports_no_io_web_or_plotting(package):
    report = probe(package)
    assert len(report["imported"]) > 1  # the package and its submodules were really walked
    assert report["forbidden"] == [], f"{package} pulls in {report['forbidden']}"


def test_the_probe_catches_an_impure_module():
    """The check itself can fail: the plotting module is outside the core and imports matplotlib."""
    assert "matplotlib" in probe("grindforce.plots")["forbidden"]
