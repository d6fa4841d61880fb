"""``shakerlab play``: play a drive file on a rig backend and write the response.

``shakerlab play --rig RIG --drive FILE --out FILE [--backend sim] [--payload NAME]
[--seed N] [--dof] [--keep-dc] [--whole] [--block N] [--json PATH]``

The drive (leg-extension setpoints, the rig's drive channels) is validated completely
before anything moves; a drive whose header names another rig or rig file is refused
before the backend is opened (:func:`shakerlab.drivers.supervisor.check_drive_header`).
The backend is opened through :func:`shakerlab.drivers.open_backend` (``--backend sim``
is the simulated rig; ``--payload`` and ``--seed`` are passed to it).

Alignment: a drive written by shakerlab names the target's span in its header (the
record holds a lead-in pad, the span and an end pad; :mod:`shakerlab.io.header`). The
response written is that span, sample for sample with the target (same length, same
start), so ``shakerlab compare TARGET RESPONSE`` compares them as they are. ``--whole``
writes the whole played record instead, pads included, with the span in its header. A
drive without a span in its header is written whole.

The response file's header: ``time_type`` RESPONSE, the drive's rig, rig fingerprint,
target and band, the drive file's name, the backend and whether the static part was
removed. An RPC III response is written FLOATING_POINT (float32; nothing is lost to a
16-bit scale).

Static part: the thesis analysed its recordings without the static (gravity) component of
the capacitive accelerometers (ch. 3.2.1). By default the static part of each
accelerometer channel is *measured at home before the drive starts*: the rig is held at
home for :data:`PREROLL` s with zero setpoints and the mean of each channel over that
pre-roll is subtracted from the response. (Measuring at rest rather than taking the
response mean keeps genuine low-frequency content of the drive in the record.)
``--keep-dc`` writes the readings as acquired, gravity included.

``--dof`` writes the six rigid-body accelerations ``x y z roll pitch yaw`` of the
platform (m/s^2, rad/s^2) through the rig's sensor transform
(:func:`shakerlab.sensors.dof_from_sensors`) instead of the platform accelerometers;
the payload's accelerometers, if any, follow unchanged.

``--json PATH`` (schema): ``{"drive", "out", "backend", "rig": str, "n_samples": int,
"sample_rate": Hz, "static_removed": bool, "dof": bool, "aligned": bool (the response is
the target's span), "span": {"start", "samples"}|null (the span in the drive's header),
"channels": [{"name", "unit", "rms"}]}``.
"""

from __future__ import annotations

import argparse
from typing import Any

#: s of zero drive at home before the drive, to measure the accelerometers' static part
PREROLL = 0.5


def register(sub: Any) -> None:
    from shakerlab.cli._common import add_backend_arguments, add_rig_argument

    p = sub.add_parser(
        "play", help="play a drive file on a rig backend (default: the simulator) and write the response",
        description="Play a drive file (leg-extension setpoints) on a rig backend and write the response.",
    )
    add_rig_argument(p)
    p.add_argument("--drive", required=True, metavar="FILE", help="drive file (.drv .rsp .csv .h5 .mat)")
    p.add_argument("--out", required=True, metavar="FILE", help="response file to write (format from suffix)")
    add_backend_arguments(p)
    p.add_argument("--dof", action="store_true", help="write the six DOF accelerations x y z roll pitch yaw")
    p.add_argument("--keep-dc", action="store_true", help="keep the static (gravity) part of the accelerometers")
    p.add_argument("--whole", action="store_true",
                   help="write the whole played record, pads included (default: the target's span)")
    p.add_argument("--block", type=int, default=None, metavar="N", help="stream in blocks of N samples")
    p.add_argument("--json", metavar="PATH", default=None, help="write a summary as JSON ('-' = stdout)")
    p.set_defaults(func=run_play)


def play_drive(rig: Any, drive: Any, *, backend: str = "sim", keep_dc: bool = False, dof: bool = False,
               block: int | None = None, whole: bool = False, name: str = "drive", **config: Any) -> Any:
    """Play ``drive`` on ``backend`` and return the response :class:`TimeHistory` (see module doc).

    Args:
        whole: return the whole played record; default: the target's span named in the
            drive's header (the whole record when it names none).
        name: how the drive is called in errors (its file).

    Raises:
        DriveRejectedError: a drive made for another rig or rig file, or one that does not
            fit the rig (channels, rate, units, envelope); nothing moved.
        SignalFileError: a span in the header that does not lie within the drive.
    """
    from shakerlab.drivers import open_backend
    from shakerlab.drivers.supervisor import check_drive_header

    check_drive_header(rig, drive, name)   # before anything is opened
    with open_backend(backend, rig, **config) as r:
        return play_drive_on(r, rig, drive, keep_dc=keep_dc, dof=dof, block=block, whole=whole, name=name,
                             backend=backend)


def play_drive_on(r: Any, rig: Any, drive: Any, *, keep_dc: bool = False, dof: bool = False,
                  block: int | None = None, whole: bool = False, name: str = "drive",
                  backend: str = "sim") -> Any:
    """:func:`play_drive` on the open rig interface ``r`` (armed here, disarmed after): the
    static part measured in a pre-roll at home, the drive, the span cut and the header."""
    import numpy as np

    from shakerlab.drivers.supervisor import check_drive_header
    from shakerlab.io.header import RESPONSE, TIME_TYPE, rig_fingerprint, span_of
    from shakerlab.signals import Channel, TimeHistory

    check_drive_header(rig, drive, name)
    span = span_of(drive, name)
    setpoints = r.validate_drive(drive)  # refuse a bad drive before anything moves
    del setpoints
    r.arm()
    n_pre = max(1, int(round(PREROLL * rig.sample_rate)))
    pre = TimeHistory(np.zeros((n_pre, 6)), rig.sample_rate, [Channel(n, "m") for n in rig.drive_names])
    static = r.play(pre)
    response = r.play(drive, block_size=block)
    r.disarm()
    data = np.array(response.data)
    if not keep_dc:
        offsets = np.array([static.column(n).mean() for n in response.names])
        data = data - offsets[None, :]
    md = dict(drive.metadata)
    if span is not None and not whole:
        data = data[span]
        md.pop("span_start")
        md.pop("span_samples")
    md.update({TIME_TYPE: RESPONSE, "rig": rig.name, "rig_sha256": rig_fingerprint(rig),
               "drive": _file_name(name), "backend": backend, "static_removed": str(not keep_dc).lower()})
    desc = "" if keep_dc else " (static part at home removed)"
    channels = [Channel(c.name, c.unit, (c.description + desc).strip()) for c in response.channels]
    out = TimeHistory(data, response.sample_rate, channels, metadata=md)
    if dof:
        from shakerlab.sensors import dof_from_sensors

        dofs = dof_from_sensors(rig, out)
        extra = [n for n in out.names if n not in rig.response_names]
        if extra:
            cols = np.column_stack([dofs.data] + [out.column(n) for n in extra])
            out = TimeHistory(cols, out.sample_rate, list(dofs.channels) + [out.channel(n) for n in extra],
                              metadata=md)
        else:
            out = TimeHistory(dofs.data, dofs.sample_rate, dofs.channels, metadata=md)
    return out


def _file_name(name: str) -> str:
    from pathlib import Path

    return Path(name).name


def run_play(args: argparse.Namespace) -> int:
    import numpy as np

    from shakerlab import io
    from shakerlab import rig as rigmod
    from shakerlab.cli._common import backend_config, write_json
    from shakerlab.io.header import span_of

    rig = rigmod.load(args.rig)
    io.format_for(args.out)   # an unknown output format fails before anything moves
    drive = io.read(args.drive)
    span = span_of(drive, args.drive)
    response = play_drive(rig, drive, backend=args.backend, keep_dc=args.keep_dc, dof=args.dof,
                          block=args.block, whole=args.whole, name=args.drive, **backend_config(args))
    io.write(args.out, response, **({"data_type": "FLOATING_POINT"} if io.format_for(args.out) == "rpc3" else {}))
    summary = {
        "drive": args.drive, "out": args.out, "backend": args.backend, "rig": rig.name,
        "n_samples": response.n_samples, "sample_rate": response.sample_rate,
        "static_removed": not args.keep_dc, "dof": args.dof, "aligned": span is not None and not args.whole,
        "span": {"start": span.start, "samples": span.stop - span.start} if span is not None else None,
        "channels": [{"name": c.name, "unit": c.unit, "rms": float(np.sqrt(np.mean(response.column(c.name) ** 2)))}
                     for c in response.channels],
    }
    write_json(args.json, summary)
    if args.json != "-":
        if span is None:
            what = "the whole record (the drive names no target span)"
        elif args.whole:
            what = f"the whole record (the target's span from sample {span.start})"
        else:
            what = f"the target's span (samples {span.start}-{span.stop - 1} of the drive)"
        print(f"played {args.drive} ({drive.duration:.2f} s) on {args.backend}: wrote {args.out}, {what}, "
              f"{response.n_samples} samples")
    return 0
