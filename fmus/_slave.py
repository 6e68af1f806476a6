"""The shared FMI side of every heactv FMU: one pythonfmu slave around one Subsystem.

FMI vocabulary lives here (value references, causality, fmi2Discard); the physics
lives in :mod:`heactv.components`.  A shim module only names its subsystem::

    class HeactvTerrain(SubsystemSlave):
        model_class = Terrain
        description = "Peat terramechanics (Wong; P1 Eqs. 5-9)"

What the base class does:

* declares every parameter of the subsystem's frozen dataclass (``causality=parameter``,
  ``variability=fixed``), every input and every output (``initial=exact``), with the unit
  both as an FMI ``unit`` attribute (and ``<UnitDefinitions>``) and in the description;
* writes the ModelStructure with the *real* direct-feedthrough dependencies of each
  output, so masters can detect algebraic loops;
* builds the parameter dataclass in ``exit_initialization_mode`` (an invalid value is
  logged with its name, value and valid range and the call returns fmi2Error);
* ``do_step(t, h)`` calls :meth:`Subsystem.advance` (fixed internal step, time
  ``t + k h/n``, never accumulated); a model that cannot take the step (non-finite
  state or output, a :class:`~heactv.components.errors.HeactvError`) logs why and
  returns False, i.e. fmi2Discard, with its state unchanged, so a master may retry
  with a smaller step;
* re-evaluates the outputs on fmi2GetReal only after fmi2SetReal changed the value of an input
  that some output depends on directly (the feedthrough): inputs that feed no output, and values
  set again unchanged, leave the outputs as they are;
* saves and restores *all* state with deep copies; serializes with pickle.

Status mapping (pythonfmu 0.7.0): a False return from ``do_step`` is fmi2Discard; a
Python exception escaping a callback is fmi2Fatal and leaves the host interpreter
corrupted (pythonfmu's error path leaks the GIL state), so no callback here lets one
escape: failures are logged at status Error/Fatal and ``do_step`` returns False.
heactv's master reads the logged status (a Discard logged at Error/Fatal is treated
as Error/Fatal).  See docs/fmus.md "Status mapping".
"""
from __future__ import annotations

import copy
import ctypes
import math
import operator
import pickle
import sys
import traceback
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from ..components._subsystem import Subsystem, all_finite
from ..components.errors import HeactvError, ParameterError
from ._units import base_units

__all__ = ["SubsystemSlave"]


def _float_list(y: Any) -> list[float]:
    """``y`` (an array or a sequence of numbers) as a new list of Python floats."""
    if isinstance(y, np.ndarray):
        return y.astype(float, copy=False).tolist()
    return [float(v) for v in y]


class SubsystemSlave(Fmi2Slave):
    """pythonfmu slave running one :class:`~heactv.components._subsystem.Subsystem`."""

    model_class: ClassVar[type[Subsystem]]
    description: ClassVar[str] = ""
    author = "heactv developers"
    license = "MIT"

    def __init_subclass__(cls, **kwargs: Any):
        super().__init_subclass__(**kwargs)
        # pythonfmu 0.7.0's binary, on every fmi2Instantiate, re-executes the shim's
        # source in the module's globals (which defines this class again) and then
        # Py_DECREFs that globals dict although it only borrowed it: after a few
        # instances the dict is freed and the host segfaults.  Give back exactly the
        # reference it takes, each time the class statement runs.
        module = sys.modules.get(cls.__module__)
        if module is not None:
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(vars(module)))

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        # pythonfmu prepends the resources folder to sys.path on every instantiation
        # and never removes it: keep one entry, so sys.path does not grow without bound.
        if self.resources:
            while sys.path.count(self.resources) > 1:
                sys.path.remove(self.resources)
        cls = self.model_class
        self._pclass = cls.params_class
        self._info = {i.name: i for i in self._pclass.info()}
        self._pvalues: dict[str, Any] = {n: i.default for n, i in self._info.items()}
        self._model: Subsystem = cls(self._pclass())
        self._x = self._model.initial_state()
        self._u = self._model.default_inputs()
        #: the outputs as a list of Python floats (fmi2GetReal gathers from it)
        self._y: list[float] = _float_list(self._model.outputs_of(0.0, self._x, self._u))
        self._y_dirty = False
        self._t = 0.0
        self._start_time = 0.0
        self._initialized = False
        self._failed: str | None = None  # why the instance cannot step (logged once)
        self._units: dict[str, str] = {}
        # fast paths of fmi2GetReal/fmi2SetReal: value-reference tuple -> compiled accessor
        self._get_cache: dict[tuple[int, ...], Any] = {}
        self._set_cache: dict[tuple[int, ...], Any] = {}
        self._vr_io: dict[int, tuple[str, int]] = {}
        #: positions of the inputs some output depends on directly (the model's feedthrough):
        #: setting only other inputs leaves the outputs as they are
        feeds = {name for deps in cls.feedthrough.values() for name in deps}
        self._feeds = frozenset(i for i, sig in enumerate(cls.inputs) if sig.name in feeds)

        for name, info in self._info.items():
            self._register_parameter(name, info)
        for i, sig in enumerate(cls.inputs):
            self._units[sig.name] = sig.unit
            self.register_variable(Real(
                sig.name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                start=float(sig.start), description=f"{sig.description} [{sig.unit}]",
                getter=lambda i=i: float(self._u[i]), setter=lambda v, i=i: self._set_input(i, v)),
                nested=False)
            self._vr_io[len(self.vars) - 1] = ("u", i)
        for i, sig in enumerate(cls.outputs):
            self._units[sig.name] = sig.unit
            self.register_variable(Real(
                sig.name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact, description=f"{sig.description} [{sig.unit}]",
                getter=lambda i=i: self._output(i)), nested=False)
            self._vr_io[len(self.vars) - 1] = ("y", i)

    # -- variables -------------------------------------------------------------------
    def _register_parameter(self, name: str, info: Any) -> None:
        def getter(name=name):
            return self._pvalues[name]

        def setter(value, name=name):
            self._pvalues[name] = value

        common = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                      description=info.description(), getter=getter, setter=setter)
        if info.kind is bool:
            var = Boolean(name, start=bool(info.default), **common)
        elif info.kind is int:
            var = Integer(name, start=int(info.default), **common)
        else:
            var = Real(name, start=float(info.default), **common)
            self._units[name] = info.unit
        self.register_variable(var, nested=False)

    def _set_input(self, i: int, value: float) -> None:
        self._u[i] = value
        self._y_dirty = True

    def _outputs_of(self, t: float, x: np.ndarray, u: np.ndarray) -> list[float]:
        """The model's outputs as a list of Python floats; a ``scalar_state`` model gets x and u as
        Python floats (the same values; its element-wise arithmetic on floats is 2x faster than on
        numpy scalars)."""
        if self.model_class.scalar_state:
            return _float_list(self._model.outputs_of(t, x.tolist(), u.tolist()))
        return _float_list(self._model.outputs_of(t, x, u))

    def _refresh_outputs(self) -> bool:
        """Re-evaluate the outputs after an input changed; False (logged) if they cannot be."""
        try:
            self._y = self._outputs_of(self._t, self._x, self._u)
        except Exception as exc:  # never escape (see exit_initialization_mode): NaN + log
            self.log(f"{self.instance_name}: outputs cannot be evaluated at t={self._t!r} s: "
                     f"{type(exc).__name__}: {exc}", Fmi2Status.error)
            return False
        self._y_dirty = False
        return True

    def _output(self, i: int) -> float:
        if self._y_dirty and not self._refresh_outputs():
            return math.nan
        return float(self._y[i])

    # -- fast fmi2GetReal / fmi2SetReal ---------------------------------------------------
    # pythonfmu's generic get_real/set_real call one Python getter/setter per variable
    # after an isinstance check; a master exchanges the same groups of value references
    # every step, so each group is compiled once into a C-level gather (operator.itemgetter)
    # over the outputs or an index list into the inputs.  Anything else (parameters, mixed
    # groups) takes pythonfmu's path, with its behaviour.
    _CACHE_MAX = 256

    def get_real(self, vrs):
        key = tuple(vrs)
        get = self._get_cache.get(key)
        if get is None:
            get = self._compile_get(key)
            if len(self._get_cache) < self._CACHE_MAX:
                self._get_cache[key] = get
        return get()

    def _compile_get(self, key: tuple[int, ...]):
        io = [self._vr_io.get(vr) for vr in key]
        if not key or any(k is None or k[0] != "y" for k in io):
            return lambda: Fmi2Slave.get_real(self, list(key))
        n = len(key)
        gather = operator.itemgetter(*[k[1] for k in io])

        def get() -> list[float]:
            if self._y_dirty and not self._refresh_outputs():
                return [math.nan] * n
            y = self._y
            return [gather(y)] if n == 1 else list(gather(y))
        return get

    def set_real(self, vrs, values):
        key = tuple(vrs)
        idx = self._set_cache.get(key)
        if idx is None:
            io = [self._vr_io.get(vr) for vr in key]
            if key and all(k is not None and k[0] == "u" for k in io):
                pos = [k[1] for k in io]
                # (positions, whether each feeds an output directly, whether any does)
                fed = [i in self._feeds for i in pos]
                idx = (pos, fed, any(fed))
            else:
                idx = False
            if len(self._set_cache) < self._CACHE_MAX:
                self._set_cache[key] = idx
        if idx is False:
            return Fmi2Slave.set_real(self, vrs, values)
        pos, fed, feeds = idx
        u = self._u
        # the outputs stay valid unless an input some output depends on directly changes value
        # (inputs that feed no output, or a held command set again, leave them as they are); a
        # zero of the other sign is a change (it may reach an output through a sign)
        check = feeds and not self._y_dirty
        for i, v, f in zip(pos, values, fed):
            if check and f and (u[i] != v or (v == 0.0 and math.copysign(1.0, u[i]) != math.copysign(1.0, v))):
                check = False
                self._y_dirty = True
            u[i] = v

    # -- FMI calls ---------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None):
        self._start_time = float(start_time)
        self._t = float(start_time)

    def exit_initialization_mode(self):
        # Never raise: pythonfmu 0.7.0's error path (handle_py_exception) throws a C++
        # exception without PyGILState_Release, which corrupts the host interpreter (a
        # later gc or exit segfaults).  A failure is logged at status Error (invalid
        # parameter) or Fatal (bug); the host reads the status from the logger callback
        # (heactv's Instance does) and every later do_step is refused.
        try:
            params = self._pclass.from_flat(self._pvalues)
            self._model = self.model_class(params)
            self._x = self._model.initial_state()
        except ParameterError as exc:
            name = exc.parameter
            owner = self._pclass.__name__
            if not name.startswith(owner + "."):
                name = f"{owner}.{name}"
            self._failed = (f"{self.instance_name}: parameter {name} = {exc.value!r} is invalid; "
                            f"valid range: {exc.valid}")
            self.log(self._failed, Fmi2Status.error)
            return
        except Exception:
            self._failed = (f"{self.instance_name}: internal error in exit_initialization_mode:\n"
                            + traceback.format_exc())
            self.log(self._failed, Fmi2Status.fatal)
            return
        self._y_dirty = True
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._failed is not None:  # initialization failed, or a bug broke the instance
            self.log(f"{self.instance_name}: step at t={current_time!r} s refused: the instance "
                     f"failed earlier ({self._failed.splitlines()[0]})", Fmi2Status.error)
            return False
        try:
            x = self._model.advance(current_time, step_size, self._x, self._u)
            t = current_time + step_size
            y = self._outputs_of(t, x, self._u)
            if not all_finite(y):
                bad = [s.name for s, v in zip(self.model_class.outputs, y) if not math.isfinite(v)]
                raise HeactvError(f"output {', '.join(bad)} is non-finite at t={t!r} s")
        except HeactvError as exc:
            self.log(f"{self.instance_name}: step from t={current_time!r} s with h={step_size!r} s "
                     f"rejected: {exc}", Fmi2Status.discard)
            return False
        except Exception:  # a bug: report it whole at status Fatal; never let it escape
            self._failed = (f"{self.instance_name}: internal error in do_step at t={current_time!r} s:\n"
                            + traceback.format_exc())
            self.log(self._failed, Fmi2Status.fatal)
            return False
        self._x, self._y, self._t, self._y_dirty = x, y, t, False
        return True

    # -- FMU state: everything, deep-copied ------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        return {
            "x": self._x.copy(), "u": self._u.copy(), "y": list(self._y), "y_dirty": self._y_dirty,
            "t": self._t, "start_time": self._start_time, "initialized": self._initialized,
            "pvalues": copy.deepcopy(self._pvalues), "params": self._model.params,
            "extra": copy.deepcopy(self._model.get_extra_state()),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        if state["params"] != self._model.params:
            self._model = self.model_class(state["params"])
        self._x = state["x"].copy()
        self._u = state["u"].copy()
        self._y = _float_list(state["y"])
        self._y_dirty = state["y_dirty"]
        self._t = state["t"]
        self._start_time = state["start_time"]
        self._initialized = state["initialized"]
        self._pvalues = copy.deepcopy(state["pvalues"])
        self._model.set_extra_state(copy.deepcopy(state["extra"]))

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)

    # -- model description ---------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] = None) -> Element:  # noqa: B006 (pythonfmu signature)
        root = super().to_xml(model_options or {})
        self._add_units(root)
        self._add_dependencies(root)
        return root

    def _add_units(self, root: Element) -> None:
        used = sorted({u for u in self._units.values() if u not in ("", "1")})
        if not used:
            return
        defs = Element("UnitDefinitions")
        for unit in used:
            exps, factor = base_units(unit)
            u_el = SubElement(defs, "Unit", name=unit)
            attrib = {k: str(v) for k, v in exps.items()}
            if factor != 1.0:
                attrib["factor"] = repr(factor)
            SubElement(u_el, "BaseUnit", attrib)
        children = list(root)
        pos = next(i for i, c in enumerate(children) if c.tag == "CoSimulation") + 1
        root.insert(pos, defs)
        variables = root.find("ModelVariables")
        for sv in variables:
            unit = self._units.get(sv.get("name"))
            real = sv.find("Real")
            if unit and unit != "1" and real is not None:
                real.set("unit", unit)

    def _add_dependencies(self, root: Element) -> None:
        index = {v.name: vr + 1 for vr, v in self.vars.items()}
        outputs = root.find("ModelStructure/Outputs")
        if outputs is None:
            return
        for unknown in outputs:
            name = self.vars[int(unknown.get("index")) - 1].name
            deps = self.model_class.feedthrough.get(name, ())
            unknown.set("dependencies", " ".join(str(index[d]) for d in deps))
            if deps:
                unknown.set("dependenciesKind", " ".join("dependent" for _ in deps))
