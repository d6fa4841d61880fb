"""Type-check shakerlab as it is installed: ``python tools/typecheck.py [mypy options]``.

The repository keeps ``drivers/``, ``twr/``, ``simulator/`` and ``rigs/`` at the top level,
but they install as ``shakerlab.drivers``, ``shakerlab.twr``, ... (``package-dir`` in
``pyproject.toml``). In the source tree mypy cannot resolve ``shakerlab.twr`` and the like
and would silently treat them as ``Any``. This script lays the Python sources out in a
temporary folder exactly as ``[tool.setuptools]`` installs them, runs mypy with the
project's ``[tool.mypy]`` settings on the package ``shakerlab`` there, and prints mypy's
messages with the paths of the source tree. Exit status: mypy's.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def layout() -> dict[str, Path]:
    """Installed package name -> source folder, from ``[tool.setuptools]``."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    package_dir: dict[str, str] = cfg["package-dir"]
    out: dict[str, Path] = {}
    for pkg in cfg["packages"]:
        parts = pkg.split(".")
        for i in range(len(parts), 0, -1):
            prefix = ".".join(parts[:i])
            if prefix in package_dir:
                out[pkg] = ROOT.joinpath(package_dir[prefix], *parts[i:])
                break
        else:
            out[pkg] = ROOT.joinpath(*parts)
    return out


def build(dest: Path) -> dict[str, str]:
    """Copy the sources into ``dest`` as installed; returns installed prefix -> source prefix."""
    prefixes: dict[str, str] = {}
    for pkg, src in layout().items():
        target = dest.joinpath(*pkg.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for f in src.iterdir():
            if f.suffix in (".py", ".pyi") or f.name == "py.typed":
                shutil.copy2(f, target / f.name)
        prefixes[pkg.replace(".", "/") + "/"] = src.relative_to(ROOT).as_posix() + "/"
    return prefixes


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    with tempfile.TemporaryDirectory(prefix="shakerlab-typecheck-") as tmp:
        prefixes = build(Path(tmp))
        cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
               "--cache-dir", str(ROOT / ".mypy_cache" / "installed"), *args, "-p", "shakerlab"]
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
    # longest prefix first, so shakerlab/drivers/ maps before shakerlab/
    order = sorted(prefixes, key=len, reverse=True)
    pattern = re.compile("^(" + "|".join(re.escape(p) for p in order) + ")", re.MULTILINE)
    for stream, text in ((sys.stdout, proc.stdout), (sys.stderr, proc.stderr)):
        stream.write(pattern.sub(lambda m: prefixes[m.group(1)], text))
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
