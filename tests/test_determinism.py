"""Same system, parameters and seeds: bit-identical results across runs and processes
(the test process vs a dask.distributed LocalCluster worker process)."""
from __future__ import annotations

import numpy as np

from oscillator.fixtures import oscillator_system, test_fmus  # noqa: F401


def _run(fmus):
    from heactv.system.engine.master import simulate
    import sys
    sys.path.insert(0, __import__("os").path.dirname(__file__))
    from oscillator.fixtures import oscillator_system as osc
    res = simulate(osc(fmus, stop=1.0), step=0.01)
    return {c: res.column(c) for c in res.columns}


def test_bit_identical_serial_and_worker(test_fmus):
    from distributed import Client, LocalCluster
    a = _run(test_fmus)
    b = _run(test_fmus)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cl, \
            Client(cl) as client:
        c = client.submit(_run, test_fmus, pure=False).result(timeout=120)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{k}: run 1 vs run 2")
        np.testing.assert_array_equal(a[k], c[k], err_msg=f"{k}: test process vs dask worker")
        assert a[k].tobytes() == c[k].tobytes(), k
