"""Batch drive generation: a whole test programme, on one machine or a Dask cluster.

One job per target x rig x payload, each a replication (identification or a shared
one, iteration, verification, drive file, report) in its own folder, run on Dask
distributed workers; the catalogue and its table list every job. The modules:

* :mod:`~shakerlab.batch.plan` -- the jobs, their folders, the identification groups;
* :mod:`~shakerlab.batch.envelope` -- the target a group's shared identification is
  designed from (the group's RMS envelope per DOF);
* :mod:`~shakerlab.batch.tasks` -- what the workers run (survey, identification, job),
  idempotent, resumable;
* :mod:`~shakerlab.batch.engine` -- the cluster and the task graph;
* :mod:`~shakerlab.batch.catalogue` -- ``catalogue.json`` and ``index.html``.

Use::

    from shakerlab.batch import make_plan, new_settings, rig_spec, run_batch

    plan = make_plan(["a.rsp", "b.rsp"], [rig_spec("leuven-hexapod")], [None, "cab-air-springs"])
    result = run_batch(plan, new_settings("out", backend="sim"), workers=2)
"""

from __future__ import annotations

from shakerlab.batch.engine import (
    DEFAULT_OUT,
    BatchProgress,
    BatchResult,
    ClusterInfo,
    connect,
    default_workers,
    new_settings,
    run_batch,
)
from shakerlab.batch.plan import (
    BACKENDS,
    BatchError,
    Group,
    JobSpec,
    Plan,
    RigSpec,
    Settings,
    make_plan,
    rig_spec,
)

__all__ = [
    "BACKENDS", "DEFAULT_OUT", "BatchError", "BatchProgress", "BatchResult", "ClusterInfo", "Group", "JobSpec",
    "Plan", "RigSpec", "Settings", "connect", "default_workers", "make_plan", "new_settings", "rig_spec",
    "run_batch",
]
