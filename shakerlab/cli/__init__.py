"""The ``shakerlab`` command line.

Each command group lives in its own module under :mod:`shakerlab.cli` and exposes
``register(subparsers)``, which adds its sub-command(s) and sets ``func`` on the parser
to a callable ``func(args) -> int``. Command modules keep heavy imports (numpy, h5py,
matplotlib, the simulator) inside their functions so that ``shakerlab --help`` stays fast.

Errors: any :class:`shakerlab.errors.ShakerlabError` (and file-system errors) ends as
one line ``shakerlab: error: ...`` on stderr with exit status 2; no traceback unless
``SHAKERLAB_DEBUG=1`` is set. An error that carries the API option fixing it
(:class:`shakerlab.errors.Fix`) names the command-line option instead
(:data:`CLI_OPTIONS`): ``--resample``, not ``resample=True``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from shakerlab import __version__
from shakerlab.errors import ShakerlabError, one_line

#: command modules, in the order their commands appear in ``--help``
COMMAND_MODULES: tuple[str, ...] = (
    "shakerlab.cli.rig",
    "shakerlab.cli.signals",
    "shakerlab.cli.comfort",
    "shakerlab.cli.target",
    "shakerlab.cli.play",
    "shakerlab.cli.compare",
    "shakerlab.cli.workflow",
    "shakerlab.cli.batch",
    "shakerlab.cli.report",
    "shakerlab.cli.checkdrive",
    "shakerlab.cli.bench",
    "shakerlab.cli.server",
    "shakerlab.cli.operator",
    "shakerlab.cli.evaluate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="shakerlab",
        description="Time Waveform Replication for six-DOF servo-hydraulic shakers.",
    )
    parser.add_argument("--version", action="version", version=f"shakerlab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        if args.command is None and argv is None and len(sys.argv) == 1:
            parser.print_help()
            return 0
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("shakerlab: interrupted", file=sys.stderr)
        return 130
    except (ShakerlabError, OSError) as exc:
        if os.environ.get("SHAKERLAB_DEBUG"):
            raise
        print(f"shakerlab: error: {one_line(exc, cli_spelling)}", file=sys.stderr)
        return 2


#: API option (keyword argument) -> the command-line option that sets it
CLI_OPTIONS: dict[str, str] = {
    "resample": "--resample",
    "band": "--band",
    "space": "--space",
    "tolerance": "--tolerance",
    "max_iterations": "--max-iterations",
    "seed": "--seed",
}


def cli_spelling(option: str, value: object) -> str | None:
    """How the CLI says ``option=value``: ``--resample`` for a switch, ``--band 0.3 40``."""
    flag = CLI_OPTIONS.get(option)
    if flag is None:
        return None
    if value is True:
        return flag
    if isinstance(value, (tuple, list)):
        return " ".join([flag, *(f"{v:g}" if isinstance(v, float) else str(v) for v in value)])
    return f"{flag} {value}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
