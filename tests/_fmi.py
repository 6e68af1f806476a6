"""Small raw-fmpy helpers for the FMU tests (independent of heactv.system)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free as free_memory

_EXTRACTED: dict[str, tuple] = {}
_KEEP: list = []  # callback structs must outlive their instances


def open_slave(fmu: Path | str, instance: str = "inst", start_time: float = 0.0,
               parameters: dict[str, float] | None = None, log: list | None = None):
    """Instantiate and initialize an FMU; returns (slave, {name: vr}, model_description).

    The FMU is extracted once per process and its library is never unloaded
    (pythonfmu binaries do not survive dlclose): free with ``free(slave)``.
    With ``log`` a list, the FMU's log messages are appended to it.
    """
    key = str(Path(fmu).resolve())
    if key not in _EXTRACTED:
        md = read_model_description(key)
        _EXTRACTED[key] = (md, extract(key))
    md, unzipdir = _EXTRACTED[key]
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=instance)
    if log is not None:
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, name, status, category, message: log.append(message.decode()))
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free_memory)
        _KEEP.append(callbacks)
        slave.instantiate(callbacks=callbacks, loggingOn=True)
    else:
        slave.instantiate()
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    slave.setupExperiment(startTime=start_time)
    slave.enterInitializationMode()
    for name, value in (parameters or {}).items():
        var = next(v for v in md.modelVariables if v.name == name)
        if var.type == "Real":
            slave.setReal([vrs[name]], [float(value)])
        elif var.type == "Integer":
            slave.setInteger([vrs[name]], [int(value)])
        else:
            slave.setBoolean([vrs[name]], [bool(value)])
    slave.exitInitializationMode()
    return slave, vrs, md


def free(slave: FMU2Slave) -> None:
    """Free the instance without unloading the shared library."""
    slave.fmi2FreeInstance(slave.component)


def run_series(slave, vrs, input_names, output_names, times, inputs) -> np.ndarray:
    """Set inputs u_k, read outputs y_k, doStep(t_k, t_{k+1}-t_k): the FMI twin of
    :func:`heactv.components._subsystem.simulate`."""
    in_vr = [vrs[n] for n in input_names]
    out_vr = [vrs[n] for n in output_names]
    out = np.empty((len(times), len(out_vr)))
    for k, t in enumerate(times):
        if in_vr:
            slave.setReal(in_vr, [float(v) for v in inputs[k]])
        out[k] = slave.getReal(out_vr)
        if k + 1 < len(times):
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=times[k + 1] - t)
    return out
