"""Runs as tasks (tools/rig/task_pool.py): the same results serially and on a local Dask cluster,
and the serial path never imports Dask."""
import dataclasses
import subprocess
import sys

import pytest
from exohil.tools.bench.sweep import same
from exohil.tools.studies.experiments import sweep
from exohil.tools.rig.task_pool import TaskPool, map_tasks

pytestmark = [pytest.mark.slow]   # docs/architecture.md, "Tests"


def test_a_sweep_on_two_workers_equals_the_serial_sweep(short_gait):
    s = short_gait.with_section(gait=dataclasses.replace(short_gait.gait, cycles=1))
    done = []
    serial = sweep(s, 2, names=("eso_mpc", "pid"), first_seed=1010, pool=TaskPool(workers=1))
    parallel = sweep(s, 2, names=("eso_mpc", "pid"), first_seed=1010, pool=TaskPool(workers=2),
                     progress=lambda d, t: done.append((d, t)))
    assert same(parallel, serial)
    assert done[-1] == (4, 4) and len(done) == 4
    mus = [r["hip_mu_deg"] for r in serial["controllers"]["eso_mpc"]["runs"]]
    assert len(set(mus)) == 2                        # two different draws, not one seed twice


def test_the_serial_path_does_not_import_dask():
    code = ("import sys, math; from exohil.tools.rig.task_pool import TaskPool, map_tasks; "
            "assert map_tasks(math.sqrt, [(4.0,), (9.0,)], TaskPool(workers=1)) == [2.0, 3.0]; "
            "import exohil.tools.cli.main, exohil.tools.studies.experiments, exohil.tools.studies.tuning; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "[]"


def test_an_existing_scheduler_runs_the_tasks():
    import math
    from distributed import LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as cluster:
        pool = TaskPool(scheduler=cluster.scheduler_address)
        assert not pool.serial and pool.describe() == f"Dask scheduler {cluster.scheduler_address}"
        assert map_tasks(math.sqrt, [(16.0,), (25.0,)], pool) == [4.0, 5.0]


def test_the_default_worker_count_comes_from_the_environment(monkeypatch):
    import pytest
    from exohil.tools.rig.errors import UserError
    monkeypatch.setenv("EXOHIL_WORKERS", "3")
    assert TaskPool().n_workers == 3 and not TaskPool().serial
    monkeypatch.setenv("EXOHIL_WORKERS", "1")
    assert TaskPool().serial
    monkeypatch.setenv("EXOHIL_WORKERS", "lots")
    with pytest.raises(UserError, match="EXOHIL_WORKERS: expected an integer in \\[1, 256\\], got 'lots'"):
        TaskPool().n_workers
