"""shakerlab: an open controller for six-degree-of-freedom servo-hydraulic shakers.

Time Waveform Replication (TWR) on Stewart-platform rigs: identify the rig's MIMO
frequency response, compute drives through its inverse and iterate them until the
rig's response matches a field-measured target. One import gives the main API::

    import shakerlab as sl

    rig = sl.load_rig()                               # the bundled Leuven hexapod
    target = sl.read(sl.bundled_target("IX"))         # or any RPC III / CSV / HDF5 / MAT file
    with sl.open_backend("sim", rig, seed=0) as backend:
        rep = sl.Replication(rig, backend, target)
        rep.identify()
        for result in rep.iterate():
            print(result.iteration, result.indicators.worst_rms_ratio)
        rep.verify()
    sl.write("drive.drv", rep.best_drive)

The names are imported on first use (PEP 562), so ``import shakerlab`` stays cheap (it
imports nothing else): the command line and the drivers do not pay for the engine, and
the engine not for the drivers. Their types are in ``__init__.pyi``.
"""

import importlib

__version__ = "0.1.0"

#: public name -> "module:attribute", imported on first access (the types are in __init__.pyi)
_API: dict[str, str] = {
    # rigs
    "Rig": "shakerlab.rig:Rig",
    "load_rig": "shakerlab.rig:load",
    "loads_rig": "shakerlab.rig:loads",
    # time histories and their files
    "Channel": "shakerlab.signals:Channel",
    "TimeHistory": "shakerlab.signals:TimeHistory",
    "read": "shakerlab.io:read",
    "write": "shakerlab.io:write",
    "bundled_target": "shakerlab.synth:bundled_target",
    # rig interfaces
    "RigInterface": "shakerlab.drivers.base:RigInterface",
    "open_backend": "shakerlab.drivers:open_backend",
    # the TWR engine
    "Replication": "shakerlab.twr.iteration:Replication",
    "ReplicationOptions": "shakerlab.twr.options:ReplicationOptions",
    "IdentificationOptions": "shakerlab.twr.options:IdentificationOptions",
    "StopCriteria": "shakerlab.twr.indicators:StopCriteria",
    "Indicators": "shakerlab.twr.indicators:Indicators",
    "FRF": "shakerlab.twr.frf:FRF",
    "replicate": "shakerlab.twr.replicate:replicate",
    # results (shakerlab.compare.compare stays in its module: the name is the module's)
    "RunFile": "shakerlab.runfile:RunFile",
    "write_report": "shakerlab.report:write_report",
}

__all__ = [
    "FRF", "Channel", "IdentificationOptions", "Indicators", "Replication", "ReplicationOptions", "Rig",
    "RigInterface", "RunFile", "StopCriteria", "TimeHistory", "__version__", "bundled_target", "load_rig",
    "loads_rig", "open_backend", "read", "replicate", "write", "write_report",
]


def __getattr__(name: str):  # type: ignore[no-untyped-def]  # typed in __init__.pyi
    try:
        target = _API[name]
    except KeyError:
        raise AttributeError(f"module 'shakerlab' has no attribute {name!r}") from None
    module, _, attr = target.partition(":")
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value           # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
