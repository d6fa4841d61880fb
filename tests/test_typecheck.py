"""The type checker sees the package as it is installed, and finds nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

# a group of its own (pytest-xdist --dist loadgroup, see pyproject.toml): handed out before the
# single tests, so that mypy (half a minute without a cache) runs beside the others, not last
pytestmark = pytest.mark.xdist_group("typecheck")

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_is_clean_on_the_installed_layout() -> None:
    # tools/typecheck.py lays the sources out as [tool.setuptools] installs them
    # (drivers/ as shakerlab/drivers, ...), so no shakerlab.* import resolves to Any
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "typecheck.py")],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success: no issues found" in proc.stdout
    checked = int(proc.stdout.rsplit("in ", 1)[1].split()[0])
    assert checked >= 90, proc.stdout  # the whole package, drivers/twr/simulator included


@pytest.mark.parametrize("module", ["shakerlab.drivers.base", "shakerlab.twr.iteration",
                                    "shakerlab.simulator.core"])
def test_layout_maps_top_level_folders_under_shakerlab(module: str) -> None:
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import typecheck
    finally:
        sys.path.pop(0)
    package = module.rsplit(".", 1)[0]
    src = typecheck.layout()[package]
    assert (src / (module.rsplit(".", 1)[1] + ".py")).is_file()
    assert src.name == package.rsplit(".", 1)[1] and src.parent == ROOT
