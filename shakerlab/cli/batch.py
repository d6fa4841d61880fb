"""``shakerlab batch``: drive generation for a whole test programme, on one machine or a cluster.

``shakerlab batch TARGET... [--rig RIG ...] [--payload P ...] [--backend sim|model]
[--out DIR] [--workers N | --scheduler tcp://HOST:PORT] [--tolerance T]
[--max-iterations N] [--identify-each] [--seed N] [--resample] [--no-report]
[--json PATH]``

One job per target x rig x payload (``rigid``: the rig file's own payload), each a
replication as ``shakerlab replicate`` makes it, in ``DIR/<job>/`` (run file, drive
file, report); ``DIR/catalogue.json`` and ``DIR/index.html`` list them
(:mod:`shakerlab.batch.catalogue`, layout in :mod:`shakerlab.batch.plan`). Jobs of one
rig and payload share one identification at their RMS envelope per DOF
(:mod:`shakerlab.batch.envelope`) unless ``--identify-each``. The jobs run on a local
Dask cluster of ``--workers`` single-threaded processes (default: the cores), or on the
cluster of ``--scheduler`` (``dask scheduler`` / ``dask worker --nthreads 1``; ``DIR``
and the targets on a file system every worker sees at the same path).

The same command again skips the complete jobs and resumes the others where their run
files stop. A bad target fails its own jobs (one-line reason in the catalogue) and no
other. Exit status: 0 every job converged, 1 some did not or failed, 2 bad options.

``--json PATH``: ``{"jobs": [row, ...] (the catalogue's), "batch": {"out", "scheduler",
"workers", "local_cluster", "dashboard" (str|null), "wall_s", "cluster_start_s",
"cluster_stop_s", "counts" {status: n},
"catalogue", "index", "skipped" [job], "retried" [job], "resumed" {job: what},
"identifications" [{"group", "ok", "reason", "run_file", "reused", "targets",
"wall_s"}]}}``.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

from shakerlab.cli.console import make_console

if TYPE_CHECKING:
    from shakerlab.batch.engine import BatchProgress

#: the catalogue's statuses, coloured
_COLOURS = {"converged": "green", "not converged": "yellow", "failed": "red"}


def register(sub: Any) -> None:
    p = sub.add_parser("batch", help="drives for many targets x rigs x payloads, on a local or Dask cluster")
    p.add_argument("targets", nargs="+", metavar="TARGET", help="target files (or bundled:IX)")
    p.add_argument("--rig", action="extend", nargs="+", default=None, metavar="RIG",
                   help="rig files or bundled rig names (default: leuven-hexapod)")
    p.add_argument("--payload", action="extend", nargs="+", default=None, metavar="P",
                   help="simulated payloads, 'rigid' for the rig file's own (default: rigid)")
    p.add_argument("--backend", choices=("sim", "model"), default="sim",
                   help="sim: the simulated hexapod (default); model: the linear plant model")
    p.add_argument("--out", default=None, metavar="DIR", help="batch folder (default: ./shakerlab-batch)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster: worker processes (default: the cores)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask scheduler's workers instead of a local cluster")
    p.add_argument("--tolerance", type=float, default=0.05, help="true RMS error ratio to reach per channel (0.05)")
    p.add_argument("--max-iterations", type=int, default=6, help="plays after identification (6)")
    p.add_argument("--identify-each", action="store_true",
                   help="identify for every target instead of once per rig and payload")
    p.add_argument("--no-report", action="store_true", help="do not write the jobs' HTML reports")
    p.add_argument("--seed", type=int, default=0, help="simulator noise and excitation seed")
    p.add_argument("--resample", action="store_true", help="resample targets whose rate is not the rig's")
    p.add_argument("--json", metavar="PATH", help="write the catalogue and the batch record as JSON ('-': stdout)")
    p.set_defaults(func=batch_command)


def _payloads(args: argparse.Namespace) -> list[str | None]:
    from shakerlab.batch import BatchError

    given = args.payload or ["rigid"]
    payloads = [None if p == "rigid" else p for p in given]
    if args.backend != "sim" and any(p is not None for p in payloads):
        raise BatchError(f"--payload applies to the simulator (--backend sim), not to {args.backend!r}")
    from shakerlab.simulator.payloads import payload_names

    known = payload_names()
    for p in payloads:
        if p is not None and p not in known:
            raise BatchError(f"--payload {p}: unknown payload (known: {', '.join(known)})")
    return payloads


def batch_command(args: argparse.Namespace) -> int:
    from shakerlab.batch import (
        DEFAULT_OUT,
        BatchError,
        make_plan,
        new_settings,
        rig_spec,
        run_batch,
    )
    from shakerlab.cli._common import write_json

    if not args.tolerance > 0:
        raise BatchError(f"--tolerance must be > 0, got {args.tolerance:g}")
    if args.max_iterations < 1:
        raise BatchError(f"--max-iterations must be >= 1, got {args.max_iterations}")
    if args.scheduler is not None and args.workers is not None:
        raise BatchError("--workers sizes the local cluster; with --scheduler the cluster's workers run the jobs")
    if args.workers is not None and args.workers < 1:
        raise BatchError(f"--workers must be >= 1, got {args.workers}")
    rigs = [rig_spec(r) for r in (args.rig or [None])]
    plan = make_plan(args.targets, rigs, _payloads(args))
    settings = new_settings(args.out or DEFAULT_OUT, backend=args.backend, tolerance=args.tolerance,
                            max_iterations=args.max_iterations, seed=args.seed, resample=args.resample,
                            identify_each=args.identify_each, report=not args.no_report)
    progress = console_progress(quiet=args.json == "-")
    result = run_batch(plan, settings, workers=args.workers, scheduler=args.scheduler, progress=progress)
    write_json(args.json, result.to_dict())
    return 0 if result.counts.get("converged", 0) == len(result.rows) else 1


def console_progress(quiet: bool = False) -> BatchProgress:
    """The batch's progress on the console (the engine is imported here, when the command runs,
    not at every start of the command line)."""
    from shakerlab.batch.engine import BatchProgress

    class ConsoleProgress(BatchProgress):
        """A bar over the jobs on a terminal; off a terminal one plain line per job
        (:mod:`shakerlab.cli.console`'s conventions)."""

        def __init__(self, quiet: bool = False) -> None:
            self.console = make_console(quiet=quiet)
            self.live = bool(self.console.is_terminal)
            self._bar: Any = None
            self._task: Any = None

        def started(self, cluster: Any, jobs: int) -> None:
            self.console.print(f"batch: {jobs} jobs on a {cluster.describe()}")
            if self.live:
                from rich.progress import (
                    BarColumn,
                    MofNCompleteColumn,
                    TextColumn,
                    TimeElapsedColumn,
                )
                from rich.progress import Progress as Bar

                self._bar = Bar(TextColumn("jobs"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.description}"), TimeElapsedColumn(), console=self.console)
                self._bar.start()
                self._task = self._bar.add_task("", total=jobs)

        def identification(self, result: Any) -> None:
            if not result.ok:
                text = f"[red]shared identification {result.group} failed[/]: {result.reason}"
            elif result.reused:
                text = f"shared identification {result.group}: reused ({result.run_file})"
            else:
                text = (f"shared identification {result.group}: {result.targets} targets' envelope, "
                        f"{result.wall_s:.1f} s")
            self.console.print(text)

        def job(self, result: Any, done: int, total: int) -> None:
            r = result.row
            worst = r["worst_rms_error_ratio"]
            colour = _COLOURS[r["status"]]
            head = "skipped (complete): " if result.skipped else ""
            if r["status"] == "failed":
                what = f"[{colour}]failed[/]: {r['reason']}"
            else:
                what = (f"[{colour}]{r['status']}[/], {r['iterations']} iterations, worst {worst:.4f}"
                        + (f" ({result.note})" if result.note else ""))
            self.console.print(f"[{done}/{total}] {result.name}: {head}{what}, {r['wall_s']:.1f} s")
            if self._bar is not None:
                self._bar.update(self._task, completed=done)

        def finished(self, result: Any) -> None:
            if self._bar is not None:
                self._bar.stop()
                self._bar = None
            counts = ", ".join(f"{n} {s}" for s, n in result.counts.items())
            self.console.print(f"{len(result.rows)} jobs in {result.wall_s:.1f} s (the cluster's start "
                               f"{result.cluster_start_s:.1f} s, shutdown {result.cluster_stop_s:.1f} s): {counts}")
            self.console.print(f"catalogue {result.out / 'catalogue.json'}; table {result.out / 'index.html'}")

    return ConsoleProgress(quiet)
