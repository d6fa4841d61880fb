"""``import shakerlab`` gives the main API in one line, lazily; the README's script runs."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

import shakerlab
from shakerlab import io

ROOT = Path(__file__).resolve().parents[1]


def readme_script() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match is not None, "README: no python block under '## Python API'"
    return match.group(1)


def test_import_shakerlab_imports_nothing_else() -> None:
    code = ("import sys; import shakerlab; "
            "print(sorted(m for m in sys.modules if m.startswith('shakerlab')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['shakerlab']"


def test_every_public_name_resolves_to_its_module() -> None:
    from shakerlab.drivers import open_backend
    from shakerlab.rig import load
    from shakerlab.twr.iteration import Replication

    assert shakerlab.load_rig is load and shakerlab.open_backend is open_backend
    assert shakerlab.Replication is Replication
    for name in shakerlab.__all__:
        assert getattr(shakerlab, name) is not None, name
        assert name in dir(shakerlab)
    try:
        shakerlab.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("an unknown name must raise AttributeError")


def test_the_readme_script_identifies_iterates_and_writes_the_drive(tmp_path: Path) -> None:
    script = readme_script()
    imports = [ln for ln in script.splitlines() if re.match(r"\s*(import|from)\s", ln)]
    assert imports == ["import shakerlab as sl"]
    # shorter than the README's run (the main job's 82 s, six iterations): a 16 s excerpt of
    # the target, two iterations, the default identification. The first play's worst DOF on
    # excerpts of IX is close to 1 (no drive): measured 0.998 for 8 s, 1.158 for 10 s, 0.978
    # for 12 s, 0.945 for 16 s (issue #13: the first drive is not yet reliably better than
    # none), so the excerpt is the one with a margin, not the shortest
    short = script.replace('sl.read(sl.bundled_target("IX"))', 'sl.read(sl.bundled_target("IX"))[:12800]', 1)
    short = short.replace("sl.ReplicationOptions()", "sl.ReplicationOptions(stop=sl.StopCriteria(max_iterations=2))", 1)
    assert short.count("[:12800]") == 1 and short.count("max_iterations=2") == 1
    (tmp_path / "script.py").write_text(short, encoding="utf-8")
    proc = subprocess.run([sys.executable, "script.py"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    errors = [float(v) for v in re.findall(r"iteration \d+: worst true RMS error ratio ([0-9.]+)", proc.stdout)]
    assert len(errors) == 2 and errors[1] < errors[0] < 1.0   # better than no drive, then better still
    drive = io.read(tmp_path / "drive.drv")
    rig = shakerlab.load_rig()
    assert drive.names == rig.drive_names and drive.sample_rate == rig.sample_rate
    # the drive is the engine's: the target's 12800 samples plus its pads, starting and ending at rest
    assert drive.n_samples > 12800 and np.all(np.abs(drive.data[[0, -1]]) < 1e-9)
    assert np.max(np.abs(drive.data)) > 1e-4
