"""1000 instantiate/free cycles of one of our FMUs in one process: RSS and sys.path
stay bounded (fmi2FreeInstance only, never freeInstance)."""
from __future__ import annotations

import gc
import sys

import psutil

from heactv.system.engine.fmu import Instance, load_fmu

from oscillator.fixtures import test_fmus  # noqa: F401


def test_instantiate_free_cycles_bounded(test_fmus):
    fmu = load_fmu(test_fmus["gain"])
    proc = psutil.Process()

    def cycle():
        inst = Instance(fmu, "g")
        inst.setup_experiment(0.0, 1.0)
        inst.enter_initialization_mode()
        inst.exit_initialization_mode()
        inst.terminate()
        inst.free()

    for _ in range(100):
        cycle()
    gc.collect()
    rss100, path100 = proc.memory_info().rss, len(sys.path)
    for _ in range(900):
        cycle()
    gc.collect()
    rss1000, path1000 = proc.memory_info().rss, len(sys.path)
    print(f"RSS after 100 cycles {rss100 / 2**20:.1f} MiB, after 1000 {rss1000 / 2**20:.1f} MiB; "
          f"sys.path {path100} -> {path1000}")
    assert path1000 == path100
    # 900 more cycles may not grow RSS by more than 20 MiB (a leak of an instance each
    # cycle grows it by far more)
    assert rss1000 - rss100 < 20 * 2**20, (rss100, rss1000)
