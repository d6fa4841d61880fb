"""``shakerlab evaluate``: the cab-suspension evaluation of thesis ch. 7.2 (Table 7.2).

::

    shakerlab evaluate [--rig RIG] [--payload cab-air-springs] [--target FILE ...]
                       [--condition IX XIV XVIII] [--compare A B ...] [--backend sim|can|serial|remote ...]
                       [--seed N] [--duration S] [--tolerance 0.05] [--max-iterations 12]
                       [--no-transmissibility] [--json PATH] [--report DIR]

Replicates each target (six-DOF cab-base accelerations, or the rig's sensor channels)
on the platform with the suspended cab on board through the TWR engine, records the
cab-floor accelerations and prints, per target, the thesis' Table 7.2 layout: weighted
r.m.s. and 5-minute VDV per DOF and combined at the input (platform) and the output
(cab floor), the output of the linear cab model driven by the same input, the VDV
attenuation of both, the thesis' measured (Table 7.2) and linear-model (Table 5.2)
values beside them, and the Directive 2002/44/EC action and limit values over 8 h with
the time to reach each. ``--condition`` takes the bundled targets of thesis conditions
(IX, XIV, XVIII); with neither ``--target`` nor ``--condition`` the three bundled ones
are used. ``--compare A B ...`` evaluates several payloads and adds a side-by-side
table and plots.

JSON (``--json PATH``, '-' = stdout)::

    {"rig": str, "backend": str, "seed": int,
     "payloads": {NAME: {"payload": str, "description": str,
        "vertical_peak_hz": float, "vertical_peak_gain": float,
        "vertical_peak_source": "random excitation" | "linear model",
        "vertical_peak_linear_hz": float, "vertical_peak_linear_gain": float,
        "targets": {LABEL: {"label": str, "condition": str | null, "duration": float,
            "dofs": {"x"|"y"|"z"|"sum"|"roll"|"pitch"|"yaw":
                     {"rms_in", "rms_out", "vdv_in", "vdv_out",          # vdv: 5-min equivalent
                      "rms_attenuation", "vdv_attenuation"}},            # fractions, 1 - out/in
            "directive_in" | "directive_out": {"action_rms"|"limit_rms"|"action_vdv"|"limit_vdv":
                     {"value", "met", "axis", "daily", "time"}},          # time: s, null = never
            "linear": {... the same keys for the linear cab model ...},
            "vertical_peak_hz", "vertical_peak_gain",                    # H1 of this replication
            "replication": {"iterations", "best_iteration", "status", "converged",
                            "band_hz", "rms_error_ratio": {DOF: float}} | {"mode": "open-loop"}}},
        "failed": {LABEL: str}}},                                        # not replicated, why
     "thesis": {"table_7_2": {...}, "table_5_2": {...}}}

Exit status 0, or 1 when a target could not be replicated (it is listed under
``failed`` and the others are evaluated), 2 on bad input. ``--mode open-loop`` plays
each target's motion through the inverse kinematics instead of replicating it (the
recorded input then differs from the target by the rig's dynamics).

``--report DIR`` writes ``evaluation.txt`` (the tables), ``evaluation.json``,
``transmissibility.png`` and ``psd_<payload>_<target>.png``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from shakerlab.cli._common import (
    add_backend_arguments,
    add_rig_argument,
    backend_config,
    write_json,
)
from shakerlab.progress import Progress


def register(sub: Any) -> None:
    from shakerlab.evaluation.run import EVALUATION_ITERATIONS

    p = sub.add_parser(
        "evaluate",
        help="evaluate a cab suspension on the rig (thesis ch. 7.2, Table 7.2)",
        description="Replicate cab-base targets with a suspended cab on board and compare the "
        "comfort values at the input and the output of the suspension.",
    )
    add_rig_argument(p)
    p.add_argument("--payload", dest="suspended_payload", default="cab-air-springs",
                   help="suspended payload (default cab-air-springs); see --list-payloads")
    p.add_argument("--compare", nargs="+", metavar="PAYLOAD", default=None,
                   help="evaluate several payloads side by side (replaces --payload)")
    p.add_argument("--target", nargs="+", metavar="FILE", default=[],
                   help="target files (DOF channels x y z roll pitch yaw, or the rig's sensors)")
    p.add_argument("--condition", nargs="+", metavar="NUMERAL", default=[],
                   help="bundled targets of thesis conditions, e.g. IX XIV XVIII")
    add_backend_arguments(p, payload=False)
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="use only the first S seconds of each target (quick runs)")
    p.add_argument("--tolerance", type=float, default=0.05,
                   help="TWR tolerance on the true RMS error ratio (default 0.05)")
    p.add_argument("--max-iterations", type=int, default=EVALUATION_ITERATIONS,
                   help=f"TWR iterations (default {EVALUATION_ITERATIONS}: with the cab's air springs "
                   "working in their end zones the rig is more non-linear than with a rigid mass; "
                   "the thesis iterated about 12 times, Table 7.1)")
    p.add_argument("--mode", choices=("twr", "open-loop"), default="twr",
                   help="twr: replicate each target (default); open-loop: play its motion "
                   "through the inverse kinematics (prescribed platform motion, no iterations)")
    p.add_argument("--no-transmissibility", action="store_true",
                   help="skip the random vertical excitation (peak from the linear model)")
    p.add_argument("--list-payloads", action="store_true", help="list the payloads and exit")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON ('-' for stdout)")
    p.add_argument("--report", metavar="DIR", help="write tables, JSON and plots to DIR")
    p.set_defaults(func=evaluate_command)


def _targets(args: argparse.Namespace, rig: Any) -> list[tuple[str, str | None, Any]]:
    from shakerlab import io
    from shakerlab.errors import SignalError
    from shakerlab.evaluation.run import thesis_condition
    from shakerlab.signals import trim

    out: list[tuple[str, str | None, Any]] = []
    conditions = list(args.condition)
    if not args.target and not conditions:
        conditions = ["IX", "XIV", "XVIII"]
    for cond in conditions:
        from shakerlab import synth

        key = cond.strip().upper()
        try:
            path = synth.bundled_target(key)
            history = io.read(path)
        except FileNotFoundError:
            # the bundled file is synthesize() with its defaults; make it when missing
            history = synth.synthesize(key, sample_rate=rig.sample_rate)
        out.append((key, key, history))
    for name in args.target:
        history = io.read(name)
        out.append((Path(name).name, thesis_condition(name), history))
    if args.duration is not None:
        if args.duration <= 0:
            raise SignalError(f"--duration must be > 0 s, got {args.duration}")
        out = [(lb, c, trim(h, 0.0, min(args.duration, h.duration))) for lb, c, h in out]
    return out


def evaluate_command(args: argparse.Namespace) -> int:
    from shakerlab import rig as rig_mod
    from shakerlab.errors import SignalError
    from shakerlab.evaluation import run, tables, thesis
    from shakerlab.simulator.payloads import PAYLOADS, build_payload, payload_names

    if args.list_payloads:
        for name in payload_names():
            desc = "" if name == "rigid" else PAYLOADS[name].__doc__ or ""
            print(name if not desc else f"{name}: {desc.strip().splitlines()[0]}")
        return 0
    rig = rig_mod.load(args.rig)
    payloads = list(args.compare) if args.compare else [args.suspended_payload]
    for name in payloads:
        if build_payload(rig, name) is None:
            raise SignalError(f"payload {name!r} is rigid: evaluate needs a suspended payload")
    if args.max_iterations < 1 or not args.tolerance > 0:
        raise SignalError("--max-iterations must be >= 1 and --tolerance > 0")
    targets = _targets(args, rig)
    twr = _twr_options(args.tolerance, args.max_iterations)
    options = backend_config(args)

    class _Lines(Progress):
        def stage(self, text: str) -> None:
            print(f"  {text}", file=sys.stderr, flush=True)

    progress = _Lines()

    evaluations = [
        run.evaluate_payload(rig, name, targets, backend=args.backend, backend_options=options,
                             seed=args.seed, twr=twr,
                             mode=args.mode, transmissibility_run=not args.no_transmissibility,
                             progress=progress)
        for name in payloads
    ]
    text = "\n\n".join(tables.evaluation_table(e) for e in evaluations)
    if len(evaluations) > 1:
        text += "\n\nside by side\n" + tables.compare_table(evaluations)
    out = sys.stderr if args.json == "-" else sys.stdout
    print(text, file=out)
    payload_json = {
        "rig": rig.name, "backend": args.backend, "seed": args.seed,
        "payloads": {e.payload: e.to_dict() for e in evaluations},
        "thesis": {
            "table_7_2": {c: {d: vars(r) for d, r in rows.items()} for c, rows in thesis.TABLE_7_2.items()},
            "table_5_2": {c: {d: vars(r) for d, r in rows.items()} for c, rows in thesis.TABLE_5_2.items()},
        },
    }
    write_json(args.json, payload_json)
    if args.report:
        _report(Path(args.report), text, payload_json, evaluations)
    failed = {f"{e.payload} {label}": why for e in evaluations for label, why in e.failures.items()}
    for what, why in failed.items():
        print(f"shakerlab: {what} not evaluated: {why}", file=sys.stderr)
    return 1 if failed else 0


def _twr_options(tolerance: float, max_iterations: int) -> dict[str, Any]:
    from shakerlab.twr.indicators import StopCriteria

    return {"stop": StopCriteria(tolerance=tolerance, max_iterations=max_iterations)}


def _report(folder: Path, text: str, payload_json: dict[str, Any], evaluations: list[Any]) -> None:
    from shakerlab.atomic import atomic_write_text
    from shakerlab.evaluation import plots

    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / "evaluation.txt", text + "\n")
    write_json(str(folder / "evaluation.json"), payload_json)
    plots.plot_transmissibility(evaluations, folder / "transmissibility.png")
    for e in evaluations:
        for t in e.targets:
            stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in f"{e.payload}_{t.label}")
            plots.plot_psd(t, folder / f"psd_{stem}.png", payload=e.payload)
