"""``shakerlab rig show RIG [--json PATH]``: geometry, leg angles, Jacobian condition,
authority ratio and achievable amplitudes per DOF at 1 Hz and 10 Hz.

JSON schema (an object): ``name``, ``source``, ``sample_rate`` (Hz), ``drive_channels``
and ``response_channels`` (names in file order), ``mid_stroke_length`` (m), ``stroke``,
``half_stroke_envelope`` (m), ``leg_angles_deg`` (6), ``jacobian_condition_home``,
``stroke_reach`` {dof: m|rad}, ``authority_ratio`` {dof: power authority, vertical = 10},
``authority_ratio_thesis`` {z: 10, y: 5, x: 4}, ``authority_velocity``, ``authority_force``,
``achievable_amplitude`` {"1 Hz": {dof: {amplitude, limited_by}}, "10 Hz": ...}.

``shakerlab rig probe RIG --backend can [--virtual] [--interface I --channel C --bitrate B]
[--json PATH]``: every valve node's identity, profile and state, read without moving
anything (:meth:`shakerlab.drivers.canbus.CanRig.probe`); exit 1 when a node does not
answer or does not fit the rig file's valve profile and EDS. JSON: ``{"bus": {...},
"valve_profile", "nodes": [{node, leg, eds, eds_problems, responds, device_type,
device_profile, identity {vendor_id, product_code, revision, serial}, heartbeat_ms,
heartbeat_state, status_word, device_state, device_mode, control_mode, problem}]}``.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser("rig", help="inspect rig definition files")
    rig_sub = p.add_subparsers(dest="rig_command", metavar="SUBCOMMAND", required=True)
    show = rig_sub.add_parser("show", help="geometry summary and capability of a rig")
    show.add_argument("rig", help="rig file or bundled rig name")
    show.add_argument("--json", metavar="PATH", help="write the summary as JSON ('-' for stdout)")
    show.set_defaults(func=show_command)
    probe = rig_sub.add_parser("probe", help="read every valve node's identity, profile and state (moves nothing)")
    probe.add_argument("rig", help="rig file or bundled rig name")
    probe.add_argument("--backend", default="can", choices=["can"], help="the bus to probe (can)")
    probe.add_argument("--virtual", action="store_true", help="probe the virtual valves instead of hardware")
    from shakerlab.cli._common import add_bus_arguments

    add_bus_arguments(probe)
    probe.add_argument("--json", metavar="PATH", help="write the findings as JSON ('-' for stdout)")
    probe.set_defaults(func=probe_command)


def probe_command(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from shakerlab import rig as rigmod
    from shakerlab.cli._common import bus_config, write_json
    from shakerlab.drivers.canbus import CanRig

    rig = rigmod.load(args.rig)
    backend = CanRig(rig, virtual=args.virtual, **bus_config(args))
    nodes = backend.probe()
    bad = [n for n in nodes if not n.get("responds") or n.get("problem")]
    report = {"bus": backend.bus_settings, "valve_profile": backend.profile.name,
              "nodes": nodes}
    if args.json == "-":
        write_json("-", report)
        return 1 if bad else 0
    console = Console()
    console.print(f"[bold]{rig.name}[/bold]: bus {report['bus']}, valve profile {report['valve_profile']}")
    t = Table(title="valve nodes (read by SDO; nothing was sent that moves a valve)")
    for col in ("node", "leg", "device type", "vendor / product / rev / serial", "NMT (heartbeat)",
                "device state", "mode / control", "check"):
        t.add_column(col)
    for n in nodes:
        if not n.get("responds"):
            t.add_row(str(n["node"]), n["leg"], "-", "-", "-", "-", "-", f"[red]{n['problem']}[/red]")
            continue
        ident = n["identity"]
        ids = " / ".join("-" if ident[k] is None else f"0x{ident[k]:X}"
                         for k in ("vendor_id", "product_code", "revision", "serial"))
        hb = n["heartbeat_state"] or f"none seen (0x1017 = {n['heartbeat_ms']} ms)"
        check = f"[red]{n['problem']}[/red]" if n["problem"] else "[green]fits[/green]"
        t.add_row(str(n["node"]), n["leg"], f"{n['device_type']} (CiA {n['device_profile']})", ids, hb,
                  f"{n['device_state']} ({n['status_word']})", f"{n['device_mode']} / {n['control_mode']}", check)
    console.print(t)
    write_json(args.json, report)
    return 1 if bad else 0


def show_command(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from shakerlab import rig as rigmod
    from shakerlab.cli._common import write_json
    from shakerlab.kinematics import DOF_NAMES, DOF_UNITS
    from shakerlab.workspace import summary

    rig = rigmod.load(args.rig)
    info: dict[str, Any] = summary(rig)
    if args.json == "-":
        write_json("-", info)
        return 0
    console = Console()
    console.print(f"[bold]{rig.name}[/bold]  {rig.description}")
    console.print(
        f"source {rig.source}\nI/O rate {rig.sample_rate:g} Hz; drives {', '.join(rig.drive_names)}; "
        f"responses {', '.join(rig.response_names)}"
    )
    console.print(
        f"mid-stroke leg length {info['mid_stroke_length']:.4f} m, stroke {rig.cylinder.stroke:g} m; "
        f"Jacobian condition at home {info['jacobian_condition_home']:.2f}"
    )
    console.print("leg angles from vertical: " + ", ".join(f"{a:.1f}°" for a in info["leg_angles_deg"]))
    t = Table(title="per-DOF capability (single DOF, sinusoidal)")
    t.add_column("DOF")
    t.add_column("stroke reach")
    t.add_column("authority (z = 10)")
    for f in info["achievable_amplitude"]:
        t.add_column(f"amplitude @ {f}")
    for i, name in enumerate(DOF_NAMES):
        unit = DOF_UNITS[i]
        row = [name, f"{info['stroke_reach'][name]:.4f} {unit}", f"{info['authority_ratio'][name]:.2f}"]
        for per in info["achievable_amplitude"].values():
            cell = per[name]
            row.append(f"{cell['amplitude']:.4g} {unit} ({cell['limited_by']})")
        t.add_row(*row)
    console.print(t)
    r = info["authority_ratio"]
    console.print(
        f"authority vertical : lateral : longitudinal = {r['z']:.1f} : {r['y']:.1f} : {r['x']:.1f} "
        "(thesis ch. 7.1.4: 10 : 5 : 4)"
    )
    write_json(args.json, info)
    return 0
