"""FMI glue shared by every component: variables with units, step checks,
input checks and a complete ModelStructure.

A subclass names its model (``model_name``); its variables are that model's table
(components.model.cores.INTERFACES), its numeric core is the one ``cores.build``
makes (when initialisation ends, so parameters set by the importer are used).
Outputs are the core's, computed when read (direct feedthrough, declared through
``depends_on``); ``do_step`` only advances the core.

A discrete block with ``any_step`` takes any step h > 0: ``do_step`` runs the
sample instants of the step (``validation.sample_instants``), each with the
inputs held over the step that contains it; between instants the outputs
hold those of the last instant, computed from the inputs it took.
"""
from __future__ import annotations

import ctypes
import functools
import gc
import math
import sys
from collections.abc import Callable
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import pythonfmu

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable

from ..model import cores, paper
from ..model.validation import sample_instants

# SI decomposition of every unit used, for <UnitDefinitions>.
UNITS = {
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "um": {"m": 1, "factor": 1e-6},
    "s": {"s": 1},
    "Hz": {"s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad2/s2": {"rad": 2, "s": -2},
    "1/V": {"kg": -1, "m": -2, "s": 3, "A": 1},
    "V/um": {"kg": 1, "m": 1, "s": -3, "A": -1, "factor": 1e6},
}
_TYPES = {float: Real, int: Integer, bool: Boolean}


REFUSAL_MARK = "rdob-refused: "
"""Start of a refusal's repr: pythonfmu's runtime logs the repr of every exception
it catches, and the C front (native/fmi2_shim.c) tells a refusal from a bug by it."""


class Refused(ValueError):
    """A deliberate refusal (bad parameter, input or result); the C front in
    front of pythonfmu's runtime reports it as fmi2Error with this message alone."""

    def __repr__(self) -> str:
        return REFUSAL_MARK + " ".join(str(self).split())


class InputError(Refused):
    """A non-finite value was set on an input."""


# pythonfmu 0.7.0's C++ runtime, on a Python exception in any call it makes
# into the slave, runs PySlaveInstance::cleanPyObject(): one Py_XDECREF each
# of the slave class, the slave instance and its log queue, pointers kept.
# It decrefs them again when the instance is freed, and keeps using them if
# the importer carries on (as it may after fmi2Error). Without a
# compensating reference the third exception on one instance, or a few
# failed initialisations of one FMU, free live objects: a segfault later,
# usually inside the garbage collector. Every entry point of the runtime
# therefore gives the three references back once per exception it lets out
# (entry points never call each other, so each exception is counted once).
_RUNTIME_STEALS_REFERENCES = pythonfmu.__version__ == "0.7.0"
_RUNTIME_ENTRY_POINTS = (
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode",
    "do_step", "terminate", "get_integer", "get_real", "get_boolean", "get_string",
    "set_integer", "set_real", "set_boolean", "set_string", "_get_fmu_state", "_set_fmu_state")


class _Marker(type):
    """Metaclass of EntryNamespace's marker: its MRO as findClass reads it, and reprs
    made once. The runtime keeps the list of ``__mro__`` and a UTF-8 copy of each
    repr at every fmi2Instantiate: one-character reprs have no copy (CPython shares
    single-byte bytes), the one that must read <class '....Fmi2Slave'> has one."""
    __mro__ = property(lambda cls: cls.findclass_mro)

    def __repr__(cls) -> str:
        return cls.findclass_repr


class EntryNamespace:
    """What an FMU's entry file (components/packaging/pythonfmu_build.py ENTRY) hands pythonfmu 0.7.0's
    findClass at each fmi2Instantiate: ``marker``, a class whose ``__mro__`` reads
    (marker, a class whose repr is <class 'm.Fmi2Slave'>), and ``give_back()``, the
    reference to the module's dict that the runtime releases without having taken it."""

    def __init__(self, namespace: dict[str, Any]) -> None:
        base = _Marker("Fmi2Slave", (), {"findclass_repr": "<class 'm.Fmi2Slave'>"})
        self.marker = _Marker("K", (base,), {"findclass_repr": "K"})
        base.findclass_mro = self.marker.findclass_mro = (self.marker, base)
        self._namespace = ctypes.py_object(namespace)
        _ENTRIES.append(self)

    def give_back(self) -> None:
        if _RUNTIME_STEALS_REFERENCES:
            ctypes.pythonapi.Py_IncRef(self._namespace)


_ENTRIES = []


def _release_runtime_leaks(resources):
    """Free what pythonfmu 0.7.0's fmi2Instantiate has just leaked, before the slave's
    __init__ runs: the copy of the resources folder it put on sys.path (the first stays),
    and findClass's list of the marker's __mro__, still among the youngest objects.
    Each is released only when the runtime's is the one reference left."""
    if not _RUNTIME_STEALS_REFERENCES:
        return
    if resources and sys.path.count(resources) > 1:
        first = sys.path.index(resources)
        repeated = [p for p in sys.path[first + 1:] if p == resources]
        sys.path[first + 1:] = [p for p in sys.path[first + 1:] if p != resources]
        for p in repeated:
            if sys.getrefcount(p) == 4:         # repeated, p, the argument, the runtime's
                ctypes.pythonapi.Py_DecRef(ctypes.py_object(p))
        del p, repeated
    mros = {id(entry.marker): entry.marker.findclass_mro for entry in _ENTRIES}
    young = gc.get_objects(generation=0)
    for obj in young:
        if type(obj) is list and len(obj) == 2 and obj[1] is mros.get(id(obj[0]), (None, False))[1] \
                and sys.getrefcount(obj) == 4:     # young, obj, the argument, the runtime's
            ctypes.pythonapi.Py_DecRef(ctypes.py_object(obj))
    del young


def _give_back_references(slave):
    if _RUNTIME_STEALS_REFERENCES:
        for obj in (type(slave), slave, slave.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


def _runtime_entry(method):
    """Wrap a method the pythonfmu runtime calls; see _RUNTIME_STEALS_REFERENCES."""
    @functools.wraps(method)
    def entry(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except BaseException:
            _give_back_references(self)
            raise
    entry._runtime_entry = True
    return entry


class RdobSlave(Fmi2Slave):
    """Base of all rdob-cosim FMUs (FMI 2.0 co-simulation): the variables of the model's
    table (components.model.cores.INTERFACES) around the core ``cores.build`` makes."""

    model_name: str | None = None
    model_description: str | None = None
    discrete = True            # sampled at Ts (the table has Ts); set per model
    any_step = False           # discrete: steps may end between sample instants (else whole samples)
    author = "rdob-cosim"
    license = "MIT"
    log_categories = dict(Fmi2Slave.log_categories,
                          logEvents="Discrete events such as CgLp resets.")

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.model_name is not None:
            cls.discrete = cores.interface(cls.model_name).discrete
        _guard_entry_points(cls)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _release_runtime_leaks(kwargs.get("resources"))
        self.modelName = self.model_name
        self.description = self.model_description
        self.default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0,
                                                    step_size=paper.TS)
        self._units = {}
        self._depends = {}
        self._getters, self._setters = {}, {}      # value reference -> accessor
        self._names = {}                             # value reference -> variable name
        self._parameters = {}                        # name -> value, as set
        self._u = {}                                 # input name -> value, the core's u
        self._inputs = []                            # names of the inputs
        self._step = (None, (0, 0.0))                # last step size from an instant, its (n, frac)
        self._stale = False                          # a parameter changed since the core was made
        self.start_time = 0.0
        self.frac = 0.0                 # samples since sample instant k (0 <= frac < 1)
        self._held = ()                 # frac > 0: the inputs instant k took, by self._inputs
        table = cores.interface(self.model_name)
        for name, (start, unit, text) in table.parameters.items():
            self.parameter(name, start, unit, text)
        for name, port in table.inputs.items():
            self.input(name, port.unit, port.description)
        for name, port in table.outputs.items():
            self.output(name, port.unit, port.description, port.depends_on, port.kind)
        self.core = self.make_core()

    # --- declarations -------------------------------------------------
    def _register(self, var: ScalarVariable, unit: str | None) -> None:
        self.register_variable(var, nested=False)
        if unit:
            self._units[var.name] = unit
        self._getters[var.value_reference] = var.getter
        self._setters[var.value_reference] = var.setter
        self._names[var.value_reference] = var.name

    def parameter(self, name: str, start: bool | int | float, unit: str | None = None,
                  description: str | None = None) -> None:
        """A fixed parameter, handed to the core when it is made."""
        kind = _TYPES[type(start)]
        values = self._parameters
        values[name] = start

        def setter(value):
            values[name] = value
            self._stale = True          # the core is rebuilt before its next use
        self._register(kind(name, start=start, causality=Fmi2Causality.parameter,
                            variability=Fmi2Variability.fixed, initial=Fmi2Initial.exact,
                            description=description, getter=lambda: values[name], setter=setter), unit)

    def input(self, name: str, unit: str | None = None, description: str | None = None) -> None:
        """A Real input, start 0, checked for finiteness when set."""
        u = self._u
        u[name] = 0.0
        self._inputs.append(name)

        def setter(value):
            if not math.isfinite(value):
                raise InputError(f"input '{name}' of {self.instance_name} is {value} "
                                 f"at t = {self.time:.6g} s")
            u[name] = value
        self._register(Real(name, start=0.0, causality=Fmi2Causality.input,
                            variability=Fmi2Variability.continuous if not self.discrete
                            else Fmi2Variability.discrete,
                            description=description, setter=setter, getter=lambda: u[name]), unit)

    def output(self, name: str, unit: str | None = None, description: str | None = None,
               depends_on: tuple[str, ...] = (), kind: type = float) -> None:
        """An output the core computes when it is read; ``depends_on`` lists inputs."""
        variability = Fmi2Variability.discrete if (self.discrete or kind is int) \
            else Fmi2Variability.continuous
        u = self._u
        self._register(_TYPES[kind](name, causality=Fmi2Causality.output,
                                    variability=variability, initial=Fmi2Initial.calculated,
                                    description=description, getter=lambda: self.core.output(name, u, self.frac)), unit)
        self._depends[name] = tuple(depends_on)

    # --- FMI life cycle -------------------------------------------------
    @property
    def Ts(self) -> float:
        """The sampling period [s] as set (the plant's: the default step)."""
        return self._parameters.get("Ts", paper.TS)

    @property
    def sample_time(self) -> float:
        """Time [s] of sample instant k, the last one at or before now."""
        return self.start_time + self.core.k * self.Ts

    @property
    def time(self) -> float:
        return self.sample_time + self.frac * self.Ts if self.discrete else self.core.time

    def _with_held(self, action: Callable[..., Any], *args: Any) -> Any:
        """``action(*args)`` with the inputs sample instant k took (frac > 0), then the
        current inputs back: between instants the outputs are instant k's, and the
        step that leaves it commits instant k with them."""
        u = self._u
        current = [u[name] for name in self._inputs]
        u.update(zip(self._inputs, self._held))
        try:
            return action(*args)
        finally:
            u.update(zip(self._inputs, current))

    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.start_time = start_time
        self._stale = True              # the core counts time from the start time

    def _remake_core(self) -> None:
        try:
            self.core = self.make_core()
        except ValueError as exc:
            raise Refused(f"{self.instance_name}: {exc}") from None
        self._stale = False
        self.frac, self._held = 0.0, ()

    def exit_initialization_mode(self) -> None:
        self._remake_core()

    def enter_initialization_mode(self) -> None:
        self._remake_core()

    # The 10 kHz path: leaner than pythonfmu's generic accessors (no type
    # checks per variable; the model description already types them), each
    # with the reference give-back inline.
    def get_real(self, vrs: list[int]) -> list[float]:
        try:
            if self._stale:                 # e.g. parameters set inside initialisation mode
                self._remake_core()
            getters, isfinite = self._getters, math.isfinite
            if self.frac:
                values = self._with_held(lambda: [getters[vr]() for vr in vrs])
            else:
                values = [getters[vr]() for vr in vrs]
            for vr, value in zip(vrs, values):
                if not isfinite(value):
                    raise Refused(f"{self.instance_name}: output '{self._names[vr]}' = {value} is "
                                  f"not finite with {self._input_text()} at t = {self.time:.6g} s")
            return values
        except BaseException:
            _give_back_references(self)
            raise

    def get_integer(self, vrs: list[int]) -> list[int]:
        try:
            if self._stale:
                self._remake_core()
            getters = self._getters
            if self.frac:
                return self._with_held(lambda: [int(getters[vr]()) for vr in vrs])
            return [int(getters[vr]()) for vr in vrs]
        except BaseException:
            _give_back_references(self)
            raise

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        try:
            setters = self._setters
            for vr, value in zip(vrs, values):
                setters[vr](value)
        except BaseException:
            _give_back_references(self)
            raise

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if self._stale:
                self._remake_core()
            if not self.discrete:
                n, frac = step_size, 0.0
            elif step_size == self._step[0] and not self.frac:    # the 10 kHz path
                n, frac = self._step[1]
            else:
                n, frac = self._instants(step_size)
                if n is None:
                    return False
            # a state that an input can drive to Inf/NaN (a filter fed 1e308) is saved
            # before the step and restored when the step made it non-finite
            saved = self.core.snapshot()
            if self.frac and n:         # instant k took its inputs in an earlier step
                self._with_held(self.advance, 1)
                if n > 1:
                    self.advance(n - 1)
            elif n:
                self.advance(n)
            if saved is not None:
                bad = self.core.nonfinite_state()
                if bad:
                    self.core.restore(saved)
                    raise Refused(f"{self.instance_name}: a step of {step_size:g} s with "
                                  f"{self._input_text()} would make {bad} not finite; refused, the "
                                  f"state is kept at t = {self.time:.6g} s")
            if frac and (n or not self.frac):      # the step contains instant k + n: it takes these inputs
                self._held = tuple(self._u[name] for name in self._inputs)
            self.frac = frac
            return True
        except BaseException:
            _give_back_references(self)
            raise

    def _instants(self, step_size: float) -> tuple[int, float] | tuple[None, None]:
        """(n, frac) of a step from here (validation.sample_instants), or (None, None)
        after logging the refusal of a step a whole-sample block cannot take."""
        n, frac = sample_instants(self.frac, step_size, self.Ts)
        if not self.any_step and (frac or n < 1):
            self.log(f"{self.instance_name}: step size {step_size:g} s is not a positive integer "
                     f"multiple of Ts = {self.Ts:g} s", Fmi2Status.error)
            return None, None
        if not self.frac:
            self._step = (step_size, (n, frac))
        return n, frac

    def _input_text(self) -> str:
        return ", ".join(f"{name} = {self._u[name]!r}" for name in self._inputs) or "no inputs"

    def _event(self, text: str) -> None:
        self.log(f"{self.instance_name}: {text}", category="logEvents")

    def make_core(self) -> cores.Core:
        """The core of the parameters as set, counting time from the start time."""
        return cores.build(self.model_name, dict(self._parameters), self.instance_name, self.start_time)

    def advance(self, n: float) -> None:
        """Commit n samples (discrete) or advance n seconds (continuous) with the inputs held."""
        if self.discrete:
            self.core.commit(self._u, n, self._event)
        else:
            self.core.advance(self._u, n)

    # --- model description ------------------------------------------------
    def to_xml(self, model_options: dict[str, str] = dict()) -> Element:
        """pythonfmu's description plus units, InitialUnknowns, dependencies and
        no build timestamp (so that rebuilding gives identical files)."""
        root = super().to_xml(model_options)
        root.attrib.pop("generationDateAndTime", None)
        index = {}
        for i, sv in enumerate(root.find("ModelVariables"), start=1):
            index[sv.get("name")] = i
            unit = self._units.get(sv.get("name"))
            if unit:
                sv[0].set("unit", unit)
            if sv[0].tag == "Real" and "start" in sv[0].attrib:    # pythonfmu writes 16 digits
                sv[0].set("start", repr(float(self._getters[int(sv.get("valueReference"))]())))
        if self._units:
            defs = Element("UnitDefinitions")
            for unit in sorted(set(self._units.values())):
                base = dict(UNITS[unit])
                SubElement(SubElement(defs, "Unit", name=unit), "BaseUnit",
                           {k: repr(v) if isinstance(v, float) else str(v)
                            for k, v in base.items()})
            root.insert(list(root).index(root.find("CoSimulation")) + 1, defs)
        structure = root.find("ModelStructure")
        for child in list(structure):
            structure.remove(child)
        for section in ("Outputs", "InitialUnknowns"):
            node = SubElement(structure, section)
            for name, deps in self._depends.items():
                attrib = {"index": str(index[name])}
                if section == "Outputs":   # InitialUnknowns: depends on all knowns
                    attrib["dependencies"] = " ".join(str(index[d]) for d in deps)
                SubElement(node, "Unknown", attrib)
        return root


def _guard_entry_points(cls):
    """Wrap every runtime entry point that ``cls`` itself defines (once)."""
    for name in _RUNTIME_ENTRY_POINTS:
        method = cls.__dict__.get(name)
        if method is not None and not getattr(method, "_runtime_entry", False):
            setattr(cls, name, _runtime_entry(method))


_HOT_PATH = ("get_real", "get_integer", "set_real", "do_step")
for _name in _RUNTIME_ENTRY_POINTS:      # RdobSlave's own and inherited ones
    if _name not in _HOT_PATH:
        setattr(RdobSlave, _name, _runtime_entry(getattr(RdobSlave, _name)))
