"""``shakerlab bench``: an area that cannot run (a missing optional package) is reported in
one line and the other areas' results are still printed and written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shakerlab.cli import bench, main


def _fails(quick: bool = False) -> dict[str, float]:
    raise ValueError("the rig file is\nbroken")


def test_an_area_that_cannot_run_loses_nothing_else(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(bench, "BENCHMARKS", {
        "missing": "shakerlab_no_such_package.bench:bench_x",
        "kinematics": bench.BENCHMARKS["kinematics"],
        "broken": f"{__name__}:_fails",
    })
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 1      # an area not run is a goal not met
    text = capsys.readouterr().out
    assert ("bench missing: not run: needs the shakerlab_no_such_package package, which is not installed"
            in text)
    assert "bench broken: not run: ValueError: the rig file is broken" in text
    doc = json.loads(out.read_text())
    assert doc["sections"]["missing"]["not_run"]["ok"] is False
    # the area that ran is all there: 65 536 poses through the inverse kinematics, in ms
    ik = doc["sections"]["kinematics"]
    assert any(0.0 < float(m["value"]) < 10_000.0 for k, m in ik.items() if "inverse" in k)


def test_every_area_names_a_function_that_takes_quick() -> None:
    """Each registered area resolves to a callable with a keyword ``quick`` (so that
    ``--only AREA`` cannot fail on a typo in the registry)."""
    import importlib
    import inspect

    for area, ref in bench.BENCHMARKS.items():
        module_name, _, func_name = ref.partition(":")
        func = getattr(importlib.import_module(module_name), func_name)
        assert callable(func), area
        assert "quick" in inspect.signature(func).parameters, area


def _seeded(quick: bool = False, seed: int = 13, jobs: int = 1) -> dict[str, float]:
    return {"seed": float(seed), "jobs": float(jobs)}


def _plain(quick: bool = False) -> dict[str, float]:
    return {"quick": float(quick)}


def test_seed_reaches_the_areas_that_take_one(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench, "BENCHMARKS", {"seeded": f"{__name__}:_seeded", "plain": f"{__name__}:_plain"})
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--seed", "14", "--jobs", "2", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())["sections"]
    assert doc["seeded"]["seed"]["value"] == 14.0 and doc["plain"]["quick"]["value"] == 1.0
    assert doc["seeded"]["jobs"]["value"] == 2.0
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["sections"]["seeded"]["seed"]["value"] == 13.0
    import inspect

    from shakerlab.twr.robustness import bench_robustness
    assert inspect.signature(bench_robustness).parameters["seed"].default == 13


@pytest.mark.parametrize("value", ["0", "two"])
def test_jobs_that_are_not_a_count_are_a_cli_error(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bench", "--jobs", value])
    assert exc.value.code == 2 and "--jobs" in capsys.readouterr().err
