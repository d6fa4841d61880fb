"""``shakerlab replicate | identify | iterate | report``: the operator workflow.

``replicate`` with no arguments is the main job: the bundled Leuven rig, the simulated
backend and the bundled harvesting target (condition IX); it writes
``./shakerlab-run/`` (``run.h5``, ``drive.drv``, ``report/``) and prints the table.
Exit status: 0 converged, 1 not converged (the reason is printed), 2 bad input. A target
refused before identification (:func:`shakerlab.workflow.validate`) leaves nothing
behind: no run file, no folder, no JSON. The drive file is the verified drive with its
header (:func:`shakerlab.workflow.write_drive`, :mod:`shakerlab.io.header`), in any
format (``--drive-out``); ``iterate --drive-out`` writes it likewise.

``--json PATH`` of replicate/iterate (schema): ``{"converged": bool, "reason": str,
"iterations": int, "best_iteration": int, "band_hz": [lo, hi], "tolerance": float,
"channels": [row], "dofs": [row], "run_file": str, "drive_file": str|null,
"drive_header": {key: str}|null (the drive file's header, :mod:`shakerlab.io.header`),
"report": str|null, "timings_s": {...}}`` with each row ``{"name", "unit",
"rms_error_ratio" (sqrt(sum e^2/sum t^2)), "energy_error_ratio" (sum e^2/sum t^2, thesis
eq. 7.3), "rms_response_ratio" (sqrt(sum r^2/sum t^2)), "response_energy_ratio" (sum
r^2/sum t^2, eq. 7.4), "target_rms", "response_rms", "weighting",
"weighted_rms_target", "weighted_rms_response", "vdv_target", "vdv_response"}``, all
on target and response band-limited to ``band_hz``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from shakerlab.cli._common import (
    add_backend_arguments,
    add_rig_argument,
    count_type,
    twin_trust_type,
)
from shakerlab.cli.console import RichProgress, make_console, print_indicator_tables


def register(sub: Any) -> None:
    p = sub.add_parser("replicate", help="identify the rig, iterate drives to tolerance, verify (the main job)")
    add_rig_argument(p)
    p.add_argument("--target", default=None,
                   help="target file, or bundled:IX (XIV, XVIII); default: bundled condition IX")
    add_backend_arguments(p)
    p.add_argument("--out", default=None, help="run file (default: shakerlab-run/run.h5)")
    p.add_argument("--drive-out", default=None, help="final drive file (default: beside the run file, drive.drv)")
    p.add_argument("--report", default=None, metavar="DIR", help="report folder (default: beside the run file, report/)")
    p.add_argument("--no-report", action="store_true", help="do not write the HTML report")
    _add_iteration_arguments(p)
    p.add_argument("--json", metavar="PATH", help="write the outcome as JSON ('-' for stdout)")
    p.set_defaults(func=replicate_command)

    p = sub.add_parser("identify", help="identify the rig's FRF for a target and start a run file")
    add_rig_argument(p)
    p.add_argument("--target", default=None, help="target file (default: bundled condition IX)")
    add_backend_arguments(p)
    p.add_argument("--out", default="shakerlab-run/run.h5", help="run file to create")
    _add_iteration_arguments(p)
    p.add_argument("--json", metavar="PATH", help="write the identification summary as JSON")
    p.set_defaults(func=identify_command)

    p = sub.add_parser("iterate", help="iterate drives on a run file that holds an identification")
    p.add_argument("run", nargs="?", help="run file (written by identify or replicate)")
    p.add_argument("--resume", metavar="RUN.h5", default=None,
                   help="continue after the last complete iteration of this run file")
    add_backend_arguments(p)
    p.add_argument("--tolerance", type=float, default=None, help="override the run's tolerance")
    p.add_argument("--max-iterations", type=int, default=None, help="override the run's iteration limit")
    p.add_argument("--drive-out", default=None, help="final drive file")
    p.add_argument("--json", metavar="PATH", help="write the outcome as JSON")
    p.set_defaults(func=iterate_command)


def _add_iteration_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tolerance", type=float, default=0.05, help="true RMS error ratio to reach per channel (0.05)")
    p.add_argument("--max-iterations", type=int, default=6, help="plays after identification (6)")
    p.add_argument("--space", choices=("dof", "sensor"), default=None,
                   help="iteration coordinates (default: the engine's, dof: poses -> rigid-body accelerations)")
    p.add_argument("--band", nargs=2, type=float, metavar=("LOW", "HIGH"), default=None,
                   help="replication band, Hz (default 0.3 40)")
    p.add_argument("--resample", action="store_true", help="resample a target whose rate is not the rig's")
    p.add_argument("--first-drive", choices=("inverse", "twin"), default=None, dest="first_drive",
                   help="the first drive: the model's inverse (default), or iterated offline on the rig file's "
                        "simulator calibrated to the identification's records (about 2 min of computing)")
    p.add_argument("--twin-plays", type=count_type("--twin-plays", "offline plays"), default=None, metavar="N",
                   dest="twin_plays",
                   help="with --first-drive twin: offline iterations on the twin for the first drive (default 24)")
    p.add_argument("--twin-corrections", type=count_type("--twin-corrections", "offline plays"), default=None, metavar="N", dest="twin_corrections",
                   help="with --first-drive twin: solve every correction on the twin too, N offline plays each")
    p.add_argument("--twin-search", type=count_type("--twin-search", "offline plays", minimum=0), default=None, metavar="N",
                   dest="twin_search",
                   help="with --twin-corrections: offline plays of each correction's band search on the twin "
                        "(default 20; 0: none)")
    p.add_argument("--twin-trust", type=twin_trust_type, default=None,
                   metavar="SHARE", dest="twin_trust",
                   help="with --twin-corrections: the share of the worst DOF over its tolerance that the first "
                        "twin correction may promise to remove (default 0.6); later ones follow what the rig "
                        "realised")


# --------------------------------------------------------------------------- commands
def _session(args: argparse.Namespace, rig: Any, target: Any, options: Any) -> Any:
    from shakerlab.cli._common import open_backend_from_args
    from shakerlab.workflow import Session

    backend = open_backend_from_args(args, rig)
    return Session(rig=rig, backend=backend, target=target, options=options,
                   progress=RichProgress(quiet=getattr(args, "json", None) == "-"))


def _options(args: argparse.Namespace) -> Any:
    from shakerlab.workflow import make_options

    extra: dict[str, Any] = {"resample": args.resample}
    if args.space:
        extra["space"] = args.space
    if args.band:
        extra["band"] = tuple(args.band)
    if getattr(args, "first_drive", None):
        extra["first_drive"] = args.first_drive
    if getattr(args, "twin_plays", None):
        extra["twin_plays"] = args.twin_plays
    if getattr(args, "twin_corrections", None):
        extra["twin_corrections"] = args.twin_corrections
    if getattr(args, "twin_search", None) is not None:
        extra["twin_search"] = args.twin_search
    if getattr(args, "twin_trust", None) is not None:
        extra["twin_trust"] = args.twin_trust
    return make_options(tolerance=args.tolerance, max_iterations=args.max_iterations, phase_seed=args.seed,
                        **extra)


def _target(args: argparse.Namespace) -> Any:
    from shakerlab.cli.compare import read_target
    from shakerlab.workflow import default_target

    return default_target() if args.target is None else read_target(args.target)


def _check_drive_out(path: Path, run_folder: Path) -> None:
    """A drive file that could not be written fails before anything is played."""
    from shakerlab import io
    from shakerlab.errors import ShakerlabError

    io.format_for(path)
    folder = path.parent
    if folder != run_folder and not folder.is_dir():
        raise ShakerlabError(f"--drive-out {path}: folder {folder} does not exist")


def _validated(session: Any, args: argparse.Namespace) -> Any:
    """The session's replication after the checks that need no rig time; a refused target
    is reported with the target file's name, before anything is opened or written."""
    from shakerlab.errors import ShakerlabError
    from shakerlab.workflow import validate

    try:
        return validate(session)
    except ShakerlabError as exc:
        exc.args = (f"{args.target or 'bundled:IX'}: {exc.args[0]}", *exc.args[1:])
        raise


def _settings(args: argparse.Namespace, rig: Any) -> dict[str, Any]:
    return {"rig": str(rig.source), "target": args.target or "bundled:IX", "backend": args.backend,
            "seed": args.seed, "payload": args.payload, "virtual": getattr(args, "virtual", False)}


def replicate_command(args: argparse.Namespace) -> int:
    from shakerlab import rig as rigmod
    from shakerlab.drivers import backend_class
    from shakerlab.runfile import RunFile
    from shakerlab.workflow import DEFAULT_OUT, replicate, write_drive

    rig = rigmod.load(args.rig)
    backend_class(args.backend)   # an unknown backend fails before anything is loaded or played
    target = _target(args)
    options = _options(args)
    run_path = Path(args.out) if args.out else DEFAULT_OUT / "run.h5"
    folder = run_path.parent
    drive_path = Path(args.drive_out) if args.drive_out else folder / "drive.drv"
    _check_drive_out(drive_path, folder)
    session = _session(args, rig, target, options)
    rep = _validated(session, args)
    with session.backend:
        outcome = replicate(session, run_path, settings=_settings(args, rig), rep=rep)
    drive = write_drive(RunFile(run_path), drive_path)
    outcome.drive_path, outcome.drive_header = drive_path, drive.metadata
    if not args.no_report:
        outcome.report_path = _write_report(run_path, Path(args.report) if args.report else folder / "report")
    return _finish(args, outcome)


def identify_command(args: argparse.Namespace) -> int:
    from shakerlab import rig as rigmod
    from shakerlab.cli._common import write_json
    from shakerlab.workflow import identify, start_run

    rig = rigmod.load(args.rig)
    session = _session(args, rig, _target(args), _options(args))
    rep = _validated(session, args)
    with session.backend:
        run = start_run(Path(args.out), session, _settings(args, rig))
        identify(session, run, rep)
    summary = run.identification_model()[1]
    session.progress.console.print(f"identification written to {args.out}")
    write_json(args.json, summary)
    return 0


def iterate_command(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from shakerlab.errors import ShakerlabError
    from shakerlab.runfile import RunFile
    from shakerlab.workflow import Session, continue_run, options_from_dict, write_drive

    path = args.resume or args.run
    if not path:
        raise ShakerlabError("iterate: give a run file (RUN.h5) or --resume RUN.h5")
    if args.drive_out:
        _check_drive_out(Path(args.drive_out), Path(path).parent)
    run = RunFile(path)
    rig = run.load_rig()
    settings = run.settings()
    options = options_from_dict(settings.get("options", {}))
    stop = options.stop
    if args.tolerance is not None:
        stop = replace(stop, tolerance=args.tolerance)
    if args.max_iterations is not None:
        stop = replace(stop, max_iterations=args.max_iterations)
    options = replace(options, stop=stop)
    from shakerlab.cli._common import open_backend_from_args

    backend = open_backend_from_args(args, rig)
    session = Session(rig=rig, backend=backend, target=run.target(), options=options,
                      progress=RichProgress(quiet=args.json == "-"))
    with session.backend:
        outcome = continue_run(session, run, resume=args.resume is not None)
    if args.drive_out:
        drive = write_drive(run, args.drive_out)
        outcome.drive_path, outcome.drive_header = Path(args.drive_out), drive.metadata
    return _finish(args, outcome)


def _write_report(run_path: Path, folder: Path) -> Path:
    from shakerlab.report import write_report

    return Path(write_report(run_path, folder))


def _finish(args: argparse.Namespace, outcome: Any) -> int:
    from shakerlab.cli._common import write_json

    print_table(outcome, make_console(stderr=args.json == "-"))
    write_json(args.json, outcome.to_dict())
    return 0 if outcome.converged else 1


def print_table(outcome: Any, console: Any) -> None:
    print_indicator_tables(console, (("replication per DOF", outcome.dofs),
                                     ("replication per channel", outcome.channels)),
                           outcome.band, outcome.tolerance)
    console.print(f"{outcome.iterations} iterations (best {outcome.best_iteration}); {outcome.reason}")
    console.print(f"run file {outcome.run_path}"
                  + (f"; drive {outcome.drive_path}" if outcome.drive_path else "")
                  + (f"; report {outcome.report_path}" if outcome.report_path else ""))
