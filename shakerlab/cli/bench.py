"""``shakerlab bench [--quick] [--json PATH]``: the performance and accuracy benchmarks.

Each area provides a function returning a mapping ``metric -> value`` or
``metric -> {"value": ..., "unit": ..., "goal": ..., "ok": bool}``; this command runs
them in turn and prints one table. JSON: ``{"machine": {...}, "quick": bool,
"sections": {area: {metric: {...}}}}``.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import os
import platform
from typing import Any

from shakerlab.cli._common import count_type, twin_trust_type

#: area -> "module:function(quick: bool) -> mapping"
BENCHMARKS: dict[str, str] = {
    "kinematics": "shakerlab.benchmark:bench_kinematics",
    "simulator": "shakerlab.simulator.bench:bench_simulator",
    "twr": "shakerlab.twr.bench:bench_twr",
    "robustness": "shakerlab.twr.robustness:bench_robustness",
    "drivers": "shakerlab.drivers.bench:bench_drivers",
    "server": "shakerlab.drivers.serverbench:bench_server",
    "evaluation": "shakerlab.evaluation.bench:bench_evaluation",
    "batch": "shakerlab.batch.bench:bench_batch",
    "console": "shakerlab.console.bench:bench_console",
}


def register(sub: Any) -> None:
    p = sub.add_parser("bench", help="run the benchmarks (speed, accuracy, streaming)")
    p.add_argument("--quick", action="store_true", help="shorter runs (CI smoke)")
    p.add_argument("--only", action="append", choices=sorted(BENCHMARKS), help="run only these areas")
    p.add_argument("--json", metavar="PATH", help="write results as JSON ('-' for stdout)")
    p.add_argument("--seed", type=int, metavar="N",
                   help="seed of the robustness family's Latin-hypercube rig variants (default 13); another "
                        "seed draws rigs nothing was tuned on")
    p.add_argument("--jobs", type=_jobs, metavar="N",
                   help="robustness cases run at once in worker processes (default 1; the numbers do not "
                        "depend on it)")
    p.add_argument("--first-drive", choices=("inverse", "twin"), dest="first_drive",
                   help="robustness: the engine's first drive, the model's inverse (default) or iterated "
                        "offline on a twin calibrated from the base rig file (shakerlab.twr.twin)")
    p.add_argument("--twin-plays", type=count_type("--twin-plays", "offline plays"), metavar="N", dest="twin_plays",
                   help="robustness, with --first-drive twin: offline iterations on the twin for the first drive "
                        "(default 24)")
    p.add_argument("--twin-corrections", type=count_type("--twin-corrections", "offline plays"), metavar="N",
                   dest="twin_corrections",
                   help="robustness: solve every correction on the twin too, with N offline plays (implies "
                        "--first-drive twin)")
    p.add_argument("--twin-search", type=count_type("--twin-search", "offline plays", minimum=0), metavar="N",
                   dest="twin_search",
                   help="robustness, with --twin-corrections: offline plays of each correction's band search "
                        "(default 20; 0: none)")
    p.add_argument("--twin-trust", type=twin_trust_type, metavar="SHARE",
                   dest="twin_trust",
                   help="robustness, with --twin-corrections: the twin's starting trust (default 0.6)")
    p.set_defaults(func=bench_command)


_jobs = count_type("--jobs", "processes")


def machine() -> dict[str, Any]:
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "system": platform.platform()}


def _normalise(result: Any) -> dict[str, dict[str, Any]]:
    """Rows ``metric -> {value, ...}``; keys starting with ``_`` are details for the JSON only."""
    out: dict[str, dict[str, Any]] = {}
    for key, val in dict(result).items():
        out[key] = dict(val) if isinstance(val, dict) else {"value": val}
    return out


def _not_run(exc: Exception) -> str:
    """One line on why an area could not run (a missing optional package named as such)."""
    if isinstance(exc, ModuleNotFoundError) and exc.name:
        return f"needs the {exc.name.split('.')[0]} package, which is not installed (pip install 'shakerlab[test]')"
    return " ".join(f"{type(exc).__name__}: {exc}".split())[:300]


def bench_command(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from shakerlab.cli._common import write_json

    console = Console(stderr=args.json == "-")
    areas = args.only or list(BENCHMARKS)
    sections: dict[str, Any] = {}
    failed = False
    for area in areas:
        module_name, _, func_name = BENCHMARKS[area].partition(":")
        console.print(f"[bold]bench {area}[/bold] ...")
        try:
            func = getattr(importlib.import_module(module_name), func_name)
            kw: dict[str, Any] = {"quick": args.quick}
            params = inspect.signature(func).parameters
            for key in ("seed", "jobs", "first_drive", "twin_plays", "twin_corrections", "twin_search",
                        "twin_trust"):
                if getattr(args, key) is not None and key in params:
                    kw[key] = getattr(args, key)
            sections[area] = _normalise(func(**kw))
        except Exception as exc:   # one area that cannot run does not lose the others' results
            reason = _not_run(exc)
            console.print(f"bench {area}: not run: {reason}", markup=False, soft_wrap=True)
            sections[area] = {"not_run": {"value": reason, "ok": False}}
    table = Table(title="shakerlab bench" + (" (quick)" if args.quick else ""))
    for col in ("area", "metric", "value", "unit", "goal", "ok"):
        table.add_column(col)
    for area, metrics in sections.items():
        for name, m in metrics.items():
            if name.startswith("_"):
                continue
            value = m.get("value")
            text = f"{value:.4g}" if isinstance(value, float) else str(value)
            ok = m.get("ok")
            if ok is False:
                failed = True
            table.add_row(area, name, text, str(m.get("unit", "")), str(m.get("goal", "")),
                          "" if ok is None else ("yes" if ok else "[red]NO[/red]"))
    console.print(table)
    info = machine()
    console.print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}")
    write_json(args.json, {"machine": info, "quick": args.quick, "sections": sections})
    return 1 if failed else 0
