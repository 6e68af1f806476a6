"""Run an .ssp in libcosim and save every real variable after every step (a child process).

Usage: python libcosim_run.py SYSTEM.ssp STEP_NS N_STEPS OUT.npz comp.var [comp.var ...]

Run in its own process: libcosim unloads the FMU binaries when the execution is
destroyed, and pythonfmu binaries do not survive an unload/reload in one process.
"""
from __future__ import annotations

import sys

import numpy as np


def main(argv):
    from libcosimpy import _internal
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    ssp, step_ns, n, out, *names = argv
    try:
        ex = CosimExecution.from_ssp_file(ssp, step_size=int(step_ns))
    except AssertionError:
        print("libcosim error:", _internal.get_last_error_message(), file=sys.stderr)
        return 3
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    where = []
    for full in names:
        comp, var = full.split(".", 1)
        idx = ex.slave_index_from_instance_name(comp)
        refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
        where.append((idx, refs[var]))
    rows = []
    for _ in range(int(n)):
        if not ex.step(1):
            print("libcosim step failed:", _internal.get_last_error_message(), file=sys.stderr)
            return 4
        rows.append([obs.last_real_values(i, [r])[0] for i, r in where])
    np.savez(out, data=np.array(rows), names=np.array(names))
    return 0


if __name__ == "__main__":
    # results saved: end without the interpreter's teardown, where a process that ran pythonfmu
    # FMUs importing numpy/scipy can abort after a correct run (docs/fmus.md, "Teardown")
    import os
    code = main(sys.argv[1:])
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
