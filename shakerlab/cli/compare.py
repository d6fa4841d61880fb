"""``shakerlab compare``: the error indicators of a response file against a target file.

``shakerlab compare TARGET RESPONSE [--rig RIG] [--band LO HI] [--channels NAME ...]
[--resample] [--tolerance T] [--json PATH] [--report DIR]``

Prints the tables ``shakerlab replicate`` prints (per DOF, per channel) for any two
time-history files, with the numbers a run file holds (:func:`shakerlab.compare.compare`):
``replicate`` then ``play`` of its drive then ``compare`` gives the replication's
verification numbers. ``TARGET`` may be ``bundled:IX`` (``XIV``, ``XVIII``): the bundled
target of that condition. A response longer than the target (``play --whole``) is cut to
the target's span named in its header. DOFs come from the rig's sensor transform when
the files hold the rig's sensor channels (``--rig``, default the bundled Leuven rig); a
DOF target gives the sensor channels through the inverse transform, as ``replicate``
reports them. The band defaults to the one in the response's header (the drive's
replication band), else 0.3-40 Hz.

Exit status: 0; 1 with ``--tolerance T`` when a channel or DOF has a true RMS error
ratio above ``T``; 2 for bad input.

``--json PATH`` (schema): ``{"target": str, "response": str, "rig": str|null,
"band_hz": [lo, hi], "sample_rate": Hz, "n_samples": int, "span": {"start", "samples"}
(the samples of RESPONSE compared), "kind": "sensor"|"dof"|"channels", "channels":
[row], "dofs": [row]|null, "tolerance": float|null, "within_tolerance": bool|null,
"report": str|null}`` with each row as in ``replicate --json``: ``{"name", "unit",
"rms_error_ratio", "energy_error_ratio", "rms_response_ratio", "response_energy_ratio",
"target_rms", "response_rms", "weighting", "weighted_rms_target",
"weighted_rms_response", "vdv_target", "vdv_response"}``.
"""

from __future__ import annotations

import argparse
from typing import Any

BUNDLED = "bundled:"


def register(sub: Any) -> None:
    from shakerlab.cli._common import add_rig_argument

    p = sub.add_parser("compare", help="error indicators of a response file against a target file",
                       description="The indicator table between a target and a response file: per channel "
                                   "and, where the rig's sensor transform gives them, per DOF.")
    p.add_argument("target", metavar="TARGET", help="target file, or bundled:IX (XIV, XVIII)")
    p.add_argument("response", metavar="RESPONSE", help="response file (e.g. written by shakerlab play)")
    add_rig_argument(p)
    p.add_argument("--band", nargs=2, type=float, metavar=("LOW", "HIGH"), default=None,
                   help="band, Hz (default: the response header's band, else 0.3 40)")
    p.add_argument("--channels", nargs="+", metavar="NAME", default=None,
                   help="compare only these channels (names, or one comma-separated list)")
    p.add_argument("--resample", action="store_true", help="resample a target whose rate is not the response's")
    p.add_argument("--tolerance", type=float, default=None,
                   help="exit 1 when a channel or DOF's true RMS error ratio is above it")
    p.add_argument("--json", metavar="PATH", default=None, help="write the indicators as JSON ('-' = stdout)")
    p.add_argument("--report", metavar="DIR", default=None, help="write an HTML page with PSD and time figures")
    p.set_defaults(func=run_compare)


def read_target(spec: str) -> Any:
    """A target file, or ``bundled:COND`` for a bundled condition."""
    from shakerlab import io

    if spec.lower().startswith(BUNDLED):
        from shakerlab.synth import bundled_target

        return io.read(bundled_target(spec[len(BUNDLED):]))
    return io.read(spec)


def run_compare(args: argparse.Namespace) -> int:
    from pathlib import Path

    from shakerlab import io
    from shakerlab import rig as rigmod
    from shakerlab.cli._common import write_json
    from shakerlab.cli.console import make_console, print_indicator_tables
    from shakerlab.compare import compare
    from shakerlab.errors import ShakerlabError
    from shakerlab.io.header import band_of

    if args.tolerance is not None and not args.tolerance > 0:
        raise ShakerlabError(f"--tolerance must be > 0, got {args.tolerance:g}")
    rig = rigmod.load(args.rig)
    target = read_target(args.target)
    response = io.read(args.response)
    band = tuple(args.band) if args.band else band_of(response.metadata, args.response)
    channels = None
    if args.channels:
        channels = [c.strip() for item in args.channels for c in item.split(",") if c.strip()]
    result = compare(target, response, rig=rig, band=band, channels=channels, resample=args.resample,
                     names=(args.target, args.response))
    report = None
    if args.report:
        from shakerlab.report import write_comparison_report

        report = write_comparison_report(result, Path(args.report), rig=rig, target_name=args.target,
                                         response_name=args.response, tolerance=args.tolerance)
    data = result.to_dict()
    rows = data["channels"] + (data["dofs"] or [])
    within = None if args.tolerance is None else all(r["rms_error_ratio"] <= args.tolerance for r in rows)
    console = make_console(stderr=args.json == "-")
    tables = [("per DOF", data["dofs"])] if data["dofs"] else []
    print_indicator_tables(console, [*tables, ("per channel", data["channels"])], result.band, args.tolerance)
    start, n = result.span
    console.print(f"{args.response}: samples {start}-{start + n - 1} against {args.target} ({n} samples, "
                  f"{result.target.sample_rate:g} Hz)"
                  + ("" if within is None else f"; {'within' if within else 'NOT within'} {args.tolerance:g}")
                  + (f"; report {report}" if report else ""))
    write_json(args.json, {"target": args.target, "response": args.response, "rig": rig.name, **data,
                           "tolerance": args.tolerance, "within_tolerance": within,
                           "report": str(report) if report else None})
    return 1 if within is False else 0
