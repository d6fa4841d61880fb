"""``shakerlab check-drive --rig RIG DRIVE [--json PATH]``: envelope check for CI.

Exit status 0 when the drive fits the rig and stays in the envelope, 1 when it leaves
the envelope (each violation says which leg, when and by how much), 2 when the file
cannot be read or does not match the rig (channels, rate, units, or a header naming
another rig or rig file: the check ``shakerlab play`` makes before anything moves).

JSON: ``{"ok": bool, "drive": path, "rig": name, "n_samples": int, "duration": s,
"violations": [str], "peaks": {"extension": [6 m], "velocity": [6 m/s],
"acceleration": [6 m/s^2]}, "limits": {"half_stroke": m, "max_velocity": [6 m/s],
"max_acceleration": m/s^2}}``.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    from shakerlab.cli._common import add_rig_argument

    p = sub.add_parser("check-drive", help="check a drive file against a rig's envelope")
    add_rig_argument(p)
    p.add_argument("drive", help="drive file (.drv/.rsp RPC III, .csv, .h5, .mat)")
    p.add_argument("--json", metavar="PATH", help="write the result as JSON ('-' for stdout)")
    p.set_defaults(func=check_drive_command)


def check_drive_command(args: argparse.Namespace) -> int:
    from shakerlab import io
    from shakerlab import rig as rigmod
    from shakerlab.cli._common import write_json
    from shakerlab.drivecheck import check_drive
    from shakerlab.drivers.supervisor import check_drive_header
    from shakerlab.errors import SignalError

    rig = rigmod.load(args.rig)
    drive = io.read(args.drive)
    check_drive_header(rig, drive, args.drive)
    try:
        result = check_drive(rig, drive)
    except SignalError as exc:
        raise SignalError(f"{args.drive}: {exc}") from None
    violations = result.report.violations()
    env = rig.envelope
    payload = {
        "ok": result.ok, "drive": args.drive, "rig": rig.name, "n_samples": drive.n_samples,
        "duration": drive.duration, "violations": violations, "peaks": result.peaks(),
        "limits": {"half_stroke": env.half_stroke, "max_velocity": env.max_velocity.tolist(),
                   "max_acceleration": env.max_acceleration},
    }
    if args.json != "-":
        if result.ok:
            print(f"{args.drive}: within the {rig.name} envelope ({drive.n_samples} samples, {drive.duration:.2f} s)")
        else:
            for line in violations:
                print(f"{args.drive}: {line}")
    write_json(args.json, payload)
    return 0 if result.ok else 1
