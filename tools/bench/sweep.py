"""The sweep speed-up figure of ``exohil bench``: the same sweep serially and on a local Dask
cluster of 2 workers, wall time of each (the cluster's start-up included) and whether the
results are identical."""
from __future__ import annotations

import json
import time

from exohil.tools.studies.experiments import sweep
from exohil.tools.rig.task_pool import TaskPool

SWEEP_CONTROLLER = "eso_mpc"


def bench_sweep(scenario, draws: int, workers=(1, 2), first_seed: int = 1000) -> dict:
    """Wall time (s) of ``sweep`` over ``draws`` draws of ``SWEEP_CONTROLLER`` for each worker count."""
    rows, results = {}, {}
    for n in workers:
        t0 = time.perf_counter()
        results[n] = sweep(scenario, draws, names=(SWEEP_CONTROLLER,), first_seed=first_seed, pool=TaskPool(workers=n))
        rows[n] = time.perf_counter() - t0
    first = workers[0]
    return {"draws": draws, "controller": SWEEP_CONTROLLER, "wall_s": {str(n): rows[n] for n in workers},
            "speedup": {str(n): rows[first] / rows[n] for n in workers},
            "identical": all(same(results[n], results[first]) for n in workers)}


def same(a: dict, b: dict) -> bool:
    """Equal results, a NaN (a diverged draw's μ) equal to a NaN."""
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
