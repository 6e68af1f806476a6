"""Small raw-fmpy helpers for the FMU tests (independent of heactv.system).

They carry the mechanics only (build, instantiate, drive, save/restore the FMU state, read a
reference CSV); the tests keep their assertions and tolerances.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free as free_memory

_EXTRACTED: dict[str, tuple] = {}
_KEEP: list = []  # callback structs must outlive their instances


def build_module_fmu(name: str):
    """A module-scoped fixture building FMU ``name`` once: ``fmu = build_module_fmu("terrain")``."""
    @pytest.fixture(scope="module")
    def fixture(tmp_path_factory) -> Path:
        # built by a child process, like heactv's own ensure_fmus (docs/reliability.md)
        from heactv.fmus.build import build_in_subprocess
        d = tmp_path_factory.mktemp(f"{name}_fmu")
        build_in_subprocess([name], d)
        return d / f"{name}.fmu"
    return fixture


def build_module_fmus(*names: str):
    """A module-scoped fixture building several FMUs into one folder: {name: path}."""
    @pytest.fixture(scope="module")
    def fixture(tmp_path_factory) -> dict[str, Path]:
        from heactv.fmus.build import build_in_subprocess
        d = tmp_path_factory.mktemp(f"{names[0]}_fmu")
        build_in_subprocess(list(names), d)
        return {name: d / f"{name}.fmu" for name in names}
    return fixture


def extracted(fmu: Path | str):
    """(model_description, unzip directory) of an FMU, extracted once per process."""
    key = str(Path(fmu).resolve())
    if key not in _EXTRACTED:
        md = read_model_description(key)
        _EXTRACTED[key] = (md, extract(key))
    return _EXTRACTED[key]


def output_dependencies(fmu: Path | str) -> dict[str, list[str]]:
    """{output name: sorted names of the variables it depends on} from the modelStructure."""
    md = extracted(fmu)[0]
    return {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}


def open_slave(fmu: Path | str, instance: str = "inst", start_time: float = 0.0,
               parameters: dict[str, float] | None = None, log: list | None = None):
    """Instantiate and initialize an FMU; returns (slave, {name: vr}, model_description).

    The FMU is extracted once per process and its library is never unloaded
    (pythonfmu binaries do not survive dlclose): free with ``free(slave)``.
    With ``log`` a list, the FMU's log messages are appended to it.
    """
    md, unzipdir = extracted(fmu)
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


def _step_series(slave, in_vr, out_vr, times, inputs, k0=0, out=None) -> np.ndarray:
    out = np.empty((len(times), len(out_vr))) if out is None else out
    for k in range(k0, len(times)):
        if in_vr:
            slave.setReal(in_vr, [float(v) for v in inputs[k]])
        out[k] = slave.getReal(out_vr)
        if k + 1 < len(times):
            slave.doStep(currentCommunicationPoint=float(times[k]),
                         communicationStepSize=float(times[k + 1] - times[k]))
    return out


def run_series(slave, vrs, input_names, output_names, times, inputs) -> np.ndarray:
    """Set inputs u_k, read outputs y_k, doStep(t_k, t_{k+1}-t_k): the FMI twin of
    :func:`heactv.components._subsystem.simulate`."""
    return _step_series(slave, [vrs[n] for n in input_names], [vrs[n] for n in output_names],
                        times, inputs)


def drive(slave, vrs, model, times, inputs, k0=0, out=None) -> np.ndarray:
    """:func:`run_series` on the inputs and outputs of ``model`` (a component class or
    instance), from row ``k0`` on, into ``out`` (rows before ``k0`` are kept) when given."""
    return _step_series(slave, [vrs[s.name] for s in model.inputs],
                        [vrs[s.name] for s in model.outputs], times, inputs, k0, out)


def fmu_series(fmu, model, times, inputs, instance: str = "inst", parameters=None,
               start_time: float = 0.0) -> np.ndarray:
    """Open a fresh instance, :func:`drive` it over the series and free it: the outputs."""
    slave, vrs, _ = open_slave(fmu, instance, start_time=start_time, parameters=parameters)
    try:
        return drive(slave, vrs, model, times, inputs)
    finally:
        free(slave)


# -- FMU state: get / set / serialize -------------------------------------------------------
class Rollback(NamedTuple):
    """Outputs of one step taken three times from one saved state (see :func:`rollback_step`)."""
    first: list        # stepped on from the live state
    again: list        # after setFMUstate(saved)
    third: list        # after setFMUstate(deSerializeFMUstate(serializeFMUstate(saved)))
    probes: dict[str, Any]


def set_and_step(slave, in_vr: Sequence[int] = (), values: Sequence[float] = (),
                 t: float | None = None, h: float | None = None) -> Callable[[], None]:
    """A perturbation for :func:`rollback_step`: set Real inputs, then (with ``t``) doStep(t, h)."""
    def perturb() -> None:
        if in_vr:
            slave.setReal(list(in_vr), [float(v) for v in values])
        if t is not None:
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    return perturb


def rollback_step(slave, out_vr, t: float, h: float, perturb: Callable[[], None] | None = None,
                  perturb_serialized: Callable[[], None] | None = None,
                  probe: Callable[[], Any] | None = None) -> Rollback:
    """Save the state, doStep(t, h) and read ``out_vr`` (first); ``perturb()``; restore the saved
    state, step and read again; serialize the saved state, ``perturb_serialized()``, deserialize,
    restore, step and read (third).  Both states are freed.  With ``probe``, its value is taken
    right after saving ("saved"), after the first step ("stepped") and after each restore
    ("restored", "deserialized").  The caller asserts on the result."""
    probes: dict[str, Any] = {}

    def take(stage: str) -> None:
        if probe is not None:
            probes[stage] = probe()

    state = slave.getFMUstate()
    take("saved")
    slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    first = slave.getReal(out_vr)
    take("stepped")
    if perturb is not None:
        perturb()
    slave.setFMUstate(state)
    take("restored")
    slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    again = slave.getReal(out_vr)
    blob = slave.serializeFMUstate(state)
    if perturb_serialized is not None:
        perturb_serialized()
    restored = slave.deSerializeFMUstate(blob)
    slave.setFMUstate(restored)
    take("deserialized")
    slave.doStep(currentCommunicationPoint=t, communicationStepSize=h)
    third = slave.getReal(out_vr)
    slave.freeFMUstate(state)
    slave.freeFMUstate(restored)
    return Rollback(first, again, third, probes)


def replay_from_saved_state(slave, vrs, model, times, inputs, k_save: int):
    """:func:`drive` up to row ``k_save``, save and serialize the state there, then drive on to the
    end three times: from the live state (first), after setFMUstate(saved) (again) and after
    setFMUstate(deSerializeFMUstate(blob)) (third).  Returns (first, again, third), each the
    whole series (rows before ``k_save`` from the common run)."""
    out = drive(slave, vrs, model, times[:k_save + 1], inputs,
                out=np.empty((len(times), len(model.outputs))))
    state = slave.getFMUstate()
    blob = slave.serializeFMUstate(state)
    first = drive(slave, vrs, model, times, inputs, k0=k_save, out=out.copy())
    slave.setFMUstate(state)
    again = drive(slave, vrs, model, times, inputs, k0=k_save, out=out.copy())
    restored = slave.deSerializeFMUstate(blob)
    slave.setFMUstate(restored)
    third = drive(slave, vrs, model, times, inputs, k0=k_save, out=out.copy())
    slave.freeFMUstate(state)
    slave.freeFMUstate(restored)
    return first, again, third


# -- reference CSVs ---------------------------------------------------------------------------
def write_reference_csv(path: Path | str, model, times, inputs, with_inputs: bool = True) -> None:
    """Write ``simulate(model, times, inputs)`` as a reference CSV: time, the inputs (unless
    ``with_inputs`` is False), the outputs; 17 significant digits, a header of the names."""
    from heactv.components._subsystem import simulate
    out = simulate(model, times, inputs)
    signals = (list(model.inputs) if with_inputs else []) + list(model.outputs)
    names = ["time"] + [s.name for s in signals]
    columns = [times, inputs, out] if with_inputs else [times, out]
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.column_stack(columns), delimiter=",", header=",".join(names), comments="",
               fmt="%.17g")


def read_reference(path: Path | str) -> tuple[list[str], np.ndarray]:
    """(header names, data rows) of a reference CSV written with ``np.savetxt``."""
    header = Path(path).read_text().splitlines()[0].split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1)


def reference_columns(path: Path | str) -> np.ndarray:
    """A reference CSV as a structured array, one field a column (``ref["time"]``)."""
    return np.genfromtxt(path, delimiter=",", names=True)


def compare_reference_csv(out, path, signals, *, rtol: float, atol: float, ref=None) -> np.ndarray:
    """``assert_allclose(out[:, j], ref[s.name], rtol, atol, err_msg=s.name)`` for the j-th of
    ``signals`` against the reference CSV at ``path`` (or the already read ``ref``); returns ref."""
    ref = reference_columns(path) if ref is None else ref
    for j, s in enumerate(signals):
        np.testing.assert_allclose(out[:, j], ref[s.name], rtol=rtol, atol=atol, err_msg=s.name)
    return ref
