"""Run an .ssp in ecos (ecospy 0.7.2) and save m1/m2 x, v after every step (a child process).

Usage: LD_PRELOAD=<venv>/lib/libtbb.so.12 python ecos_run.py SYSTEM.ssp STEP N OUT.npy PARAMETER_SET
"""
import sys

import numpy as np


def main(argv):
    from ecospy import EcosSimulation
    ssp, step, n, out, pset = argv
    sim = EcosSimulation(ssp_path=ssp, step_size=float(step))
    sim.init(parameter_set=pset)
    rows = []
    for _ in range(int(n)):
        sim.step(1)
        rows.append([sim.get_real(name) for name in ("m1::x", "m1::v", "m2::x", "m2::v")])
    sim.terminate()
    np.save(out, np.array(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
