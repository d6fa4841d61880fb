"""``shakerlab target``: synthetic field targets (thesis Table 3.1 conditions).

``shakerlab target synth --condition IX [--duration 81.92] [--seed N] [--rate 800]
[--rig RIG] [--format F] [--data-type T] [--json PATH] OUT`` writes six-DOF cab-base
accelerations of a combine harvester (channels ``x y z roll pitch yaw`` in m/s^2 and
rad/s^2), or with ``--rig`` the rig's accelerometer channels (m/s^2), in the format of
OUT's suffix (RPC III ``.rsp``/``.drv``/``.tim``, ``.csv``, ``.h5``, ``.mat``). RPC III
files are FLOATING_POINT unless ``--data-type SHORT_INTEGER``. It prints the weighted
RMS, 5-minute VDV (the record's VDV scaled by the fourth-root time rule,
``VDV_T (300 s / T)^(1/4)``, as the thesis adjusts its VDVs to five minutes) and crest
factor per DOF; the calibrated conditions hold thesis Tables 3.2 and 7.2 within 10 % for
any ``--duration`` from 60 s to 600 s (tested at 60, 300 and 600 s with seeds 1-3).
``--json PATH`` (``-`` = stdout) writes::

    {"file": "IX.rsp", "condition": "IX", "description": "...", "calibrated": true,
     "parent": "IX", "seed": 2009, "sample_rate": 800.0, "n_samples": 65536,
     "channels": ["x", ...],
     "comfort": {"x": {"weighting": "Wd", "rms": 0.087, "vdv_5min": 0.42, "crest": 3.1},
                 ...}}

``shakerlab target list [--json PATH]`` lists the conditions of Table 3.1 and which are
calibrated against the thesis' comfort values.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    target = sub.add_parser(
        "target",
        help="synthetic field targets (combine-harvester cab base, thesis Table 3.1)",
        description="Synthesise representative field targets.",
    )
    tsub = target.add_subparsers(dest="target_command", metavar="SUBCOMMAND")
    target.set_defaults(func=lambda args: _no_subcommand(target))

    synth = tsub.add_parser(
        "synth",
        help="synthesise a condition of thesis Table 3.1",
        description="Synthesise six-DOF cab-base accelerations of a combine harvester for "
        "a condition of thesis Table 3.1 (calibrated against Tables 3.2 and 7.2 for V, "
        "VII, IX, X, XIV, XVIII).",
    )
    synth.add_argument("output", metavar="OUT", help="output file (.rsp .drv .tim .csv .h5 .mat)")
    synth.add_argument("--condition", required=True, metavar="NUMERAL",
                       help="Table 3.1 condition: I ... XVIII")
    synth.add_argument("--duration", type=float, default=None, metavar="S",
                       help="record length, s, >= 10 (default 81.92; the thesis' comfort "
                       "values hold from 60 to 600)")
    synth.add_argument("--seed", type=int, default=None, help="random seed (default 2009)")
    synth.add_argument("--rate", type=float, default=None, metavar="HZ",
                       help="sample rate, Hz, >= 100 (default 800)")
    synth.add_argument("--rig", default=None,
                       help="write the rig's accelerometer channels instead of DOF channels "
                       "(rig file or bundled rig name)")
    synth.add_argument("--format", default=None, help="output format, overriding the suffix")
    synth.add_argument("--data-type", dest="data_type", default="FLOATING_POINT",
                       choices=("FLOATING_POINT", "SHORT_INTEGER"),
                       help="RPC III sample type (default FLOATING_POINT)")
    synth.add_argument("--json", metavar="PATH", default=None,
                       help="write a summary as JSON ('-' = stdout)")
    synth.set_defaults(func=run_synth)

    lst = tsub.add_parser("list", help="list the conditions of thesis Table 3.1")
    lst.add_argument("--json", metavar="PATH", default=None, help="write JSON ('-' = stdout)")
    lst.set_defaults(func=run_list)


def _no_subcommand(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def comfort_summary(history: Any) -> dict[str, dict[str, float | str]]:
    """Weighted RMS, 5-minute VDV and crest factor of each DOF channel of ``history``."""
    from shakerlab import comfort
    from shakerlab.synth import DOF_WEIGHTINGS

    out: dict[str, dict[str, float | str]] = {}
    for name, wname in DOF_WEIGHTINGS.items():
        if name not in history.names:
            continue
        aw = comfort.weight(history.column(name), history.sample_rate, wname)
        out[name] = {
            "weighting": wname,
            "rms": float(comfort.effective_rms(aw)),
            "vdv_5min": float(comfort.vdv_equivalent(
                comfort.vdv(aw, history.sample_rate), history.duration, 300.0)),
            "crest": float(comfort.crest_factor(aw)),
        }
    return out


def run_synth(args: argparse.Namespace) -> int:
    from shakerlab import io, synth
    from shakerlab.cli._common import write_json

    cond = synth.condition(args.condition)
    seed = synth.DEFAULT_SEED if args.seed is None else args.seed
    history = synth.synthesize(
        cond,
        duration=synth.DEFAULT_DURATION if args.duration is None else args.duration,
        sample_rate=synth.DEFAULT_RATE if args.rate is None else args.rate,
        seed=seed,
    )
    values = comfort_summary(history)
    out = history
    if args.rig is not None:
        from shakerlab import rig as rigmod
        from shakerlab.sensors import sensors_from_dof

        out = sensors_from_dof(rigmod.load(args.rig), history)
    options: dict[str, Any] = {}
    if io.format_for(args.output, args.format) == "rpc3":
        options["data_type"] = args.data_type
    io.write(args.output, out, format=args.format, **options)

    summary = {
        "file": args.output,
        "condition": cond.numeral,
        "description": cond.description,
        "calibrated": cond.calibrated,
        "parent": cond.parent,
        "seed": seed,
        "sample_rate": out.sample_rate,
        "n_samples": out.n_samples,
        "channels": list(out.names),
        "comfort": values,
    }
    if args.json == "-":
        write_json("-", summary)
        return 0
    note = "calibrated" if cond.calibrated else f"uncalibrated, path gains of {cond.parent}"
    print(f"{args.output}: condition {cond.numeral} ({cond.description}; {note}), "
          f"{out.n_samples} samples at {out.sample_rate:g} Hz, channels {' '.join(out.names)}")
    print(f"{'DOF':<6}{'weighting':>10}{'RMS':>10}{'VDV 5 min':>11}{'crest':>8}")
    for name, v in values.items():
        print(f"{name:<6}{v['weighting']:>10}{v['rms']:>10.4f}{v['vdv_5min']:>11.4f}"
              f"{v['crest']:>8.3f}")
    write_json(args.json, summary)
    return 0


def run_list(args: argparse.Namespace) -> int:
    from shakerlab.cli._common import write_json
    from shakerlab.synth_conditions import CONDITIONS

    rows = [
        {"numeral": c.numeral, "description": c.description, "speed_kmh": c.speed_kmh,
         "drum_rpm": c.drum_rpm, "fan_rpm": c.fan_rpm, "header": c.header,
         "surface": c.surface, "calibrated": c.calibrated, "parent": c.parent}
        for c in CONDITIONS.values()
    ]
    if args.json == "-":
        write_json("-", rows)
        return 0
    for r in rows:
        note = "calibrated" if r["calibrated"] else f"uses {r['parent']}"
        print(f"{r['numeral']:<6}{r['description']:<58}{note}")
    write_json(args.json, rows)
    return 0
