"""Run an exported SSP (``orchestrator.export.ssp.export_ssp``) in two other
co-simulation engines, libcosim (``libcosimpy``) and ecos (``ecospy``), and
record chosen variables at every communication point.

While stepping, both engines use the same master as our
``mode="jacobi"``: every instance steps with the inputs of the previous
communication point, then every connection is transferred. Both first
*propagate the initial values*: before the first step they get outputs and
set inputs once per instance, so at t = 0 every input already holds the
consistent value of its source (a Gauss-Seidel pass at t = 0). Our Jacobi
master does the same (orchestrator.cosim.initial_values), so an exported SSP
reproduces it as exported (tests/test_engines.py). ``initial_inputs`` puts
given values on inputs for the first step only (a tool for experiments).

The FMUs are pythonfmu FMUs. The engine loads them into this Python
process, which has libpython loaded already, as pythonfmu's runtime needs.
"""
from __future__ import annotations

import ctypes
import os
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING
from xml.etree.ElementTree import fromstring

import numpy as np

from components.model.validation import positive, step_count

if TYPE_CHECKING:
    from enum import Enum
    from types import ModuleType

HINTS = {"libcosim": "pip install libcosimpy",
         "ecos": "pip install ecospy; apt-get install libtbb12"}
_SSD = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
        "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
        "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


def require(engine: str) -> ModuleType | tuple[ModuleType, ...]:
    """Import the engine's Python package and its native library, or raise
    ImportError saying how to install it. Returns the package's modules."""
    try:
        if engine == "libcosim":
            import libcosimpy
            from libcosimpy import CosimEnums, CosimExecution, CosimLogging, CosimManipulator, CosimObserver
            return CosimEnums, CosimExecution, CosimLogging, CosimManipulator, CosimObserver, _libcosimc(libcosimpy)
        if engine == "ecos":
            import ecospy                         # loads libecosc.so, which needs libtbb.so.12
            return ecospy
    except (ImportError, OSError) as exc:
        raise ImportError(f"{engine} is not usable ({exc}): {HINTS[engine]}") from exc
    raise ValueError(f"unknown engine '{engine}' (choose from {', '.join(HINTS)})")


def _libcosimc(libcosimpy: ModuleType) -> ctypes.CDLL:
    """libcosimc, the C library libcosimpy wraps, opened from the file libcosimpy loads (the dynamic
    loader opens a library once, so this is the same library, with the same last error). libcosimpy's
    public modules offer neither libcosim's last error message nor a sample reader that keeps step 0
    (run_libcosim); only its private ``_internal`` module reaches libcosimc, so libcosimc's public C API
    (cosim.h) is called here through ctypes."""
    name = "cosimc.dll" if os.name == "nt" else "libcosimc.so"
    path = Path(libcosimpy.__file__).resolve().parent / "libcosimc" / name
    return ctypes.CDLL(str(path) if path.is_file() else name)      # else where the loader looks, as libcosimpy


def _c_function(library: ctypes.CDLL, name: str, restype: type | None, argtypes: list[type]):
    """The C function ``name`` of ``library``, typed."""
    function = getattr(library, name)
    function.restype, function.argtypes = restype, argtypes
    return function


def _last_error(libcosimc: ctypes.CDLL) -> str:
    """libcosim's message about the call that failed last (cosim_last_error_message)."""
    return _c_function(libcosimc, "cosim_last_error_message", ctypes.c_char_p, [])().decode("utf-8", "replace")


def read_ssd(ssp_path: str | Path) -> tuple[dict[str, str], list[tuple[str, str]],
                                            dict[str, dict[str, tuple[str, str]]]]:
    """(connector types {"inst.var": "Real"|...}, connections [(src, dst)],
    parameter sets {set name: {"inst.var": (type, value text)}}) of an .ssp."""
    with zipfile.ZipFile(ssp_path) as archive:
        root = fromstring(archive.read("SystemStructure.ssd"))
    types, sets = {}, {}
    for component in root.iterfind("ssd:System/ssd:Elements/ssd:Component", _SSD):
        name = component.get("name")
        for connector in component.iterfind("ssd:Connectors/ssd:Connector", _SSD):
            kind = next(iter(connector), None)
            types[f"{name}.{connector.get('name')}"] = kind.tag.split("}")[1] if kind is not None else "Real"
        for pset in component.iterfind("ssd:ParameterBindings/ssd:ParameterBinding/"
                                       "ssd:ParameterValues/ssv:ParameterSet", _SSD):
            values = sets.setdefault(pset.get("name"), {})
            for parameter in pset.iterfind("ssv:Parameters/ssv:Parameter", _SSD):
                value = next(iter(parameter))
                values[f"{name}.{parameter.get('name')}"] = (value.tag.split("}")[1], value.get("value"))
    connections = [(f"{c.get('startElement')}.{c.get('startConnector')}",
                    f"{c.get('endElement')}.{c.get('endConnector')}")
                   for c in root.iterfind("ssd:System/ssd:Connections/ssd:Connection", _SSD)]
    return types, connections, sets


def _step_total(stop_time, step):
    """Number of steps of ``step`` in ``stop_time`` (a whole number, or ValueError)."""
    return step_count(stop_time, positive("step", step))


def _split(port):
    instance, _, variable = port.partition(".")
    if not variable:
        raise ValueError(f"'{port}' is not 'instance.variable'")
    return instance, variable


def run_libcosim(ssp_path: str | Path, stop_time: float, step: float = 1e-4, record: Sequence[str] = ("plant.y",),
                 initial_inputs: Mapping[str, float] | None = None,
                 log_level: str = "warning") -> dict[str, np.ndarray]:
    """Run ``ssp_path`` with libcosim's fixed-step master. Returns {"time": array, port: array}.

    Sample k is taken after k steps (k = 0: after initialisation) at time
    k * step, exactly (libcosim counts time in nanoseconds, so ``step`` must
    be whole nanoseconds). ``record`` names "instance.variable"s (Real or
    Integer). ``initial_inputs`` {"instance.input": value} overrides those
    inputs for the first step only (libcosim's override manipulator, reset
    after the first step).

    Semantics, from libcosim's source (github.com/open-simulation-platform/
    libcosim: src/cosim/algorithm/fixed_step_algorithm.cpp,
    src/cosim/slave_simulator.cpp, src/cosim/time.hpp,
    src/cosim/observer/time_series_observer.cpp, src/cosim/ssp/ssp_loader.cpp):
      * initialize(): start values and SSP parameter values are set in the
          instantiated state. Then, in initialization mode, N rounds (N = the
          number of simulators) of get outputs / transfer / set inputs run "to
          propagate initial values". Then fmi2ExitInitializationMode, one more
          get and transfer. So the first step's inputs are already consistent
          at t = 0; ours are not.
      * do_step(t): each simulator (in a thread pool) sets its pending inputs,
          calls fmi2DoStep(t, h) and reads its outputs. Then all connections
          are transferred. An output read after the step to t + h reflects the
          state at t + h and the inputs set at t, exactly as in our Jacobi.
      * fmi2DoStep gets t_k = k*h as a double, and h as t_{k+1} - t_k computed
          in doubles, which is not exactly h (relative error ~1e-13 at
          t ~ 0.1 s). A continuous-time FMU (the plant) therefore drifts from a
          run with the exact h at about that level. A step that is a binary
          fraction of a second (e.g. 2**-9 s) gives bit-identical results.
      * The time-series observer samples once at initialisation (step 0) and
          after every step.
      * SSP parameters: libcosim's default parameter set takes each
          component's first ParameterSet, whatever its name.
    """
    CosimEnums, CosimExecution, CosimLogging, CosimManipulator, CosimObserver, libcosimc = require("libcosim")
    REAL, INTEGER = CosimEnums.CosimVariableType.REAL, CosimEnums.CosimVariableType.INTEGER
    n = _step_total(stop_time, step)
    step_ns = round(step * 1e9)
    if step_ns < 1 or abs(step_ns * 1e-9 - step) > 1e-12 * step:
        raise ValueError(f"libcosim's step is whole nanoseconds; {step} s is not")
    CosimLogging.log_output_level(getattr(CosimLogging.CosimLogLevel, log_level.upper()))
    try:
        execution = CosimExecution.CosimExecution.from_ssp_file(str(Path(ssp_path).resolve()),
                                                                step_size=step_ns)
    except AssertionError:
        raise RuntimeError(f"libcosim cannot load {ssp_path}: {_last_error(libcosimc)}") from None
    observer = CosimObserver.CosimObserver.create_time_series()
    manipulator = CosimManipulator.CosimManipulator.create_override()
    try:
        slaves = {info.name.decode(): info.index for info in execution.slave_infos()}
        variables = {}

        def lookup(port: str) -> tuple[int, int, Enum]:
            instance, variable = _split(port)
            if instance not in slaves:
                raise ValueError(f"{port}: no instance '{instance}' (has: {', '.join(slaves)})")
            if instance not in variables:
                variables[instance] = {v.name.decode(): (v.reference, CosimEnums.CosimVariableType(v.type))
                                       for v in execution.slave_variables(slaves[instance])}
            if variable not in variables[instance]:
                raise ValueError(f"{port}: no variable '{variable}' in '{instance}'")
            return (slaves[instance],) + variables[instance][variable]

        targets = {port: lookup(port) for port in record}
        for port, (_, _, kind) in targets.items():
            if kind not in (REAL, INTEGER):
                raise ValueError(f"{port}: only Real and Integer variables can be recorded")
        overrides = [(lookup(port), float(value)) for port, value in (initial_inputs or {}).items()]
        execution.add_observer(observer)
        for index, ref, kind in targets.values():
            observer.start_time_series(index, ref, kind)
        execution.add_manipulator(manipulator)
        for (index, ref, _), value in overrides:
            manipulator.slave_real_values(index, [ref], [value])
        ok = execution.step(1)
        for (index, ref, kind), _ in overrides:
            manipulator.reset_variables(index, kind, [ref])
        if ok and n > 1:
            ok = execution.step(n - 1)
        if not ok:
            raise RuntimeError(f"libcosim: {_last_error(libcosimc)}")
        out = {}
        for port, (index, ref, kind) in targets.items():
            # libcosimpy's time_series_real_samples trims by counting step
            # numbers equal to 0, which drops a sample when step 0 is read;
            # call libcosimc directly.
            ctype, name = ((ctypes.c_double, "cosim_observer_slave_get_real_samples") if kind == REAL
                           else (ctypes.c_int, "cosim_observer_slave_get_integer_samples"))
            values, steps, times = (ctype * (n + 1))(), (ctypes.c_int64 * (n + 1))(), (ctypes.c_int64 * (n + 1))()
            get = _c_function(libcosimc, name, ctypes.c_int64,
                              [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64,
                               ctypes.c_size_t, type(values), type(steps), type(times)])
            count = get(ctypes.cast(observer.ptr(), ctypes.c_void_p), index, ref, 0, n + 1, values, steps, times)
            if count != n + 1 or list(steps) != list(range(n + 1)):
                raise RuntimeError(f"libcosim recorded {count} samples of {port}, expected {n + 1}")
            out.setdefault("time", np.array(times, dtype=float) * 1e-9)
            out[port] = np.array(values, dtype=float if kind == REAL else int)
        out.setdefault("time", np.arange(n + 1) * step)
        return out
    finally:
        execution = None       # frees the FMU instances before the observer and manipulator go
        observer = manipulator = None


def run_ecos(ssp_path: str | Path, stop_time: float, step: float = 1e-4, record: Sequence[str] = ("plant.y",),
             initial_inputs: Mapping[str, float] | None = None, parameter_set: str | None = None,
             log_level: str = "warn") -> dict[str, np.ndarray]:
    """Run ``ssp_path`` with ecos' fixed-step master. Returns {"time": array, port: array}.

    Sample k is read after k steps (k = 0: after init), at the time ecos
    reports, which is a running sum of ``step``. ``record`` names
    "instance.variable"s (Real, Integer or Boolean, typed by the .ssd's
    connectors). ``initial_inputs`` {"instance.input": value} are set after
    init, so they replace the propagated initial inputs for the first step.
    ``parameter_set`` is the SSP ParameterSet to apply. By default it is the
    .ssd's only set name. If the .ssd has several names (exports made before
    orchestrator.export.ssp.PARAMETER_SET, one name per component), every value is
    set before init instead, since ecos applies only one named set.

    Semantics, from ecos' source (github.com/Ecos-platform/ecos:
    src/ecos/simulation.cpp, src/ecos/algorithm/fixed_step_algorithm.cpp,
    src/ecos/ssp/ssp_loader.cpp, src/ecos/structure/simulation_structure.cpp):
      * init(t0, parameterSet): every instance enters initialization mode,
          and only then gets the named parameter set. N rounds (N = the number
          of instances) of set inputs / get outputs / transfer propagate the
          initial values. Then exit initialization mode, get, transfer, set,
          get. So the first step's inputs are consistent at t = 0, as in
          libcosim. Our FMUs compute outputs in initialization mode with the
          parameters they had when they entered it, so the values ecos
          propagates use the FMU defaults, not the SSP's values (the FMUs use
          the SSP's values from exit on).
      * step(): each instance sets its inputs, calls fmi2DoStep(t, h) with the
          fixed h (t = the running sum of h), and reads its outputs. This is
          Jacobi: outputs at t + h reflect the inputs of t. Then all
          connections are transferred, and each instance sets its inputs and
          reads its outputs once more. So a value read between steps is, for an
          output with direct feedthrough, already recomputed with the inputs
          just transferred. What the next step transfers is the value read
          right after its own doStep. plant.y has no feedthrough, so it reads
          the same either way.
      * SSP ParameterSets are collected by name across components, and a set
          is applied only if init() gets its name.
      * The step has no error path: an exception in the engine ends the
          process.
    """
    ecospy = require("ecos")
    n = _step_total(stop_time, step)
    types, _, sets = read_ssd(ssp_path)
    ecospy.EcosLib.set_log_level(log_level)
    getters = {"Real": "get_real", "Integer": "get_integer", "Boolean": "get_bool"}
    setters = {"Real": ("set_real", float), "Integer": ("set_integer", int),
               "Boolean": ("set_bool", lambda text: text in ("true", "1"))}
    # ecos unpacks an .ssp into /tmp/ecos_ssp_* and leaves it there (1.3 MB
    # per load); it also loads an unpacked directory, which we then remove.
    unpacked = tempfile.TemporaryDirectory(prefix="rdob-ecos-")
    with zipfile.ZipFile(ssp_path) as archive:
        archive.extractall(unpacked.name)
    try:
        sim = ecospy.EcosSimulation(step_size=step, ssp_path=unpacked.name)
    except BaseException:
        unpacked.cleanup()
        raise
    try:
        def ident(port: str) -> str:
            instance, variable = _split(port)
            return f"{instance}::{variable}"
        if parameter_set is None and len(sets) > 1:
            for values in sets.values():
                for port, (kind, text) in values.items():
                    name, convert = setters[kind]
                    getattr(sim, name)(ident(port), convert(text))
        elif parameter_set is None and sets:
            parameter_set = next(iter(sets))
        if not sim.init(parameter_set=parameter_set):
            raise RuntimeError(f"ecos init failed: {ecospy.EcosLib.get_last_error()}")
        for port, value in (initial_inputs or {}).items():
            sim.set_real(ident(port), float(value))
        reads = [(port, getattr(sim, getters[types.get(port, "Real")]), ident(port)) for port in record]
        out = {port: np.empty(n + 1, dtype=float if types.get(port, "Real") == "Real" else int)
               for port in record}
        time = np.empty(n + 1)
        time[0] = sim.get_time()
        for port, get, identifier in reads:
            out[port][0] = get(identifier)
        for k in range(1, n + 1):
            time[k] = sim.step()
            for port, get, identifier in reads:
                out[port][k] = get(identifier)
        sim.terminate()
        return {"time": time, **out}
    finally:
        sim.free()
        unpacked.cleanup()
