"""The compiled Model Exchange loop: me_master.MeSimulation's integration run by me_executor.c.

Python initialises the FMUs (``MeSimulation._initialize``) and plans the connections
(the co-simulation's StepPlan, as flat tables by executor._Tables); the C loop then runs
the grid loop, the intervals between events, the fixed-order DOP853 (the tableau of
orchestrator.cosim.dop853_tableau, handed over as arrays), the root finding and the
event iteration over the FMUs' fmi2 ME functions, in me_master's order and with its
arithmetic, so both give the same bits (tests/test_me_executor.py). It returns to Python
at each chunk's end, at a runaway and at a failure, which Python raises as me_master does.

The library is built as the step executor is (executor.compile_library, the same cache);
without a C compiler ``library()`` is None and ``MeSimulation.run(executor="auto")`` runs
the Python loop.
"""
from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from fmpy.fmi1 import FMICallException

from . import dop853_tableau as tableau
from .executor import DIVERGED, _Plan, _Stage, _Tables, compile_library, run_chunks
from .executor import choose as executor_choose
from .plan import Diverged, RowSink, Runaway

if TYPE_CHECKING:
    from .me_master import MeSimulation

HERE = Path(__file__).resolve().parent
SOURCES = (HERE / "me_executor.c", HERE / "step_executor.c")       # the first includes the second
LIBRARIES = ("-lm",)                                                # nextafter, rint, sqrt

# me_executor.c's enum of an instance's functions, in this order
FUNCTIONS = ("fmi2SetTime", "fmi2SetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators",
             "fmi2GetContinuousStates", "fmi2EnterEventMode", "fmi2NewDiscreteStates", "fmi2EnterContinuousTimeMode",
             "fmi2CompletedIntegratorStep", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate")
STAGE_FAILED, FMI_FAILED, TERMINATE, UNSETTLED, STEP_TOO_SMALL, FSUM_OVERFLOW, OUT_OF_MEMORY = range(2, 9)


class _MeFmu(ctypes.Structure):
    """me_executor.c's ``MeFmu``: an instance's component, ME functions, sizes and message count."""
    _fields_ = [("component", ctypes.c_void_p), ("f", ctypes.c_void_p * len(FUNCTIONS)), ("nx", ctypes.c_int),
                ("nz", ctypes.c_int), ("logged", ctypes.c_void_p)]


class _MePlan(ctypes.Structure):
    """me_executor.c's ``MePlan``: the connections, the instances, the tableau, the state, a failure."""
    _fields_ = [("plan", _Plan), ("n_inputs", ctypes.c_int), ("inputs", ctypes.POINTER(_Stage)),
                ("n_fmus", ctypes.c_int), ("fmus", ctypes.POINTER(_MeFmu)), ("nx", ctypes.c_int),
                ("nz", ctypes.c_int), ("rtol", ctypes.c_double), ("atol", ctypes.c_double),
                *[(name, ctypes.c_void_p) for name in ("A", "B", "C", "E3", "E5", "D")],
                ("time", ctypes.c_double), ("next_event", ctypes.c_double), ("h_last", ctypes.c_double),
                ("events", ctypes.c_longlong), ("x", ctypes.c_void_p), ("fmu", ctypes.c_int),
                ("function", ctypes.c_int), ("status", ctypes.c_int), ("before", ctypes.c_longlong),
                ("t", ctypes.c_double)]


_LIBRARY = []


def library() -> ctypes.CDLL | None:
    """The loaded ME loop (ctypes.CDLL: the GIL is released while it runs), or None when it cannot be built."""
    if not _LIBRARY:
        path = compile_library("me_executor", SOURCES, LIBRARIES)
        lib = None
        if path is not None:
            lib = ctypes.CDLL(str(path))
            lib.rdob_me_execute.restype = ctypes.c_longlong
            lib.rdob_me_execute.argtypes = (ctypes.POINTER(_MePlan), ctypes.c_longlong, ctypes.c_longlong,
                                            ctypes.c_void_p, ctypes.POINTER(ctypes.c_int))
        _LIBRARY.append(lib)
    return _LIBRARY[0]


def choose(executor: str) -> str:
    """'c' or 'python' for an ``executor`` argument ('auto' takes C when it can be built)."""
    return executor_choose(executor, library, "the compiled Model Exchange loop")


def _doubles(values):
    return np.ascontiguousarray(values, dtype=np.float64)


class _MeTables:
    """A MeSimulation after its initialisation as the C loop's tables; holds every array the C side points into."""

    def __init__(self, lib, sim, runaway, step, n):
        self.tables = _Tables(lib, sim._plan, len(sim.slots), runaway, step, n)
        self.tables.sig[:] = sim._sig
        self.inputs = [self.tables._exchange(ex, lib, False) for ex in sim._inputs]
        self.input_stages = (_Stage * max(len(self.inputs), 1))(*self.inputs)
        self.fmus = (_MeFmu * len(sim.insts))(*[self._fmu(inst) for inst in sim.insts])
        self.x = _doubles(sim.x).copy()
        self.tableau = [_doubles(getattr(tableau, name)) for name in ("A", "B", "C", "E3", "E5", "D")]
        self.me = _MePlan(self.tables.plan, len(self.inputs), self.input_stages, len(sim.insts), self.fmus,
                          len(self.x), sum(inst.nz for inst in sim.insts), sim.rtol, sim.atol,
                          *[a.ctypes.data for a in self.tableau], sim.time, sim.next_event, sim._h, sim.events,
                          self.x.ctypes.data, -1, -1, 0, 0, 0.0)

    @staticmethod
    def _fmu(inst):
        functions = [ctypes.cast(inst.fmu.dll[name], ctypes.c_void_p).value for name in FUNCTIONS]
        return _MeFmu(inst.fmu.component, (ctypes.c_void_p * len(FUNCTIONS))(*functions), inst.nx, inst.nz,
                      ctypes.addressof(inst.log_count))


def run_c(sim: MeSimulation, record: RowSink, runaway: Runaway, n: int, step: float,
          progress: Callable[[int, int], object] | None) -> None:
    """The n communication points of the initialised ``sim`` in the C loop, into ``record``; leaves
    ``sim``'s time, states, next event, step size, event count and signals as the Python loop does,
    and raises what it raises (plan.Diverged, the instances' FMUError, EventLoopUnsettled)."""
    lib = library()
    t = _MeTables(lib, sim, runaway, step, n)
    code = ctypes.c_int(0)

    def execute(k: int, end: int, rows: np.ndarray) -> tuple[int, int]:
        done = lib.rdob_me_execute(ctypes.byref(t.me), k, end, rows.ctypes.data, ctypes.byref(code))
        return done, code.value
    try:
        code_value, k = run_chunks(n, len(sim.slots), record, progress, execute)
    finally:
        me = t.me
        sim.time, sim.next_event, sim._h, sim.events = me.time, me.next_event, me.h_last, me.events
        sim.x, sim._sig[:] = t.x.copy(), t.tables.sig.tolist()
    _raise(code_value, sim, t, runaway, (k - 1) * step)


def _raise(code, sim, t, runaway, t_row):
    """The exception of a C loop's return ``code`` (none for DONE), worded as the Python loop's."""
    me = t.me
    if code == DIVERGED:
        runaway.check(t_row, sim._sig)
        raise AssertionError("the compiled ME loop saw a runaway that plan.Runaway does not")
    if code == STAGE_FAILED:
        ex = (t.tables.entries + list(sim._inputs))[me.fmu]
        raise ex.instance.failure(f"{ex.function.__name__} failed")
    if code == FMI_FAILED:
        reason = str(FMICallException(FUNCTIONS[me.function], me.status))
        raise sim.insts[me.fmu].failure(reason, since=me.before)
    if code == TERMINATE:
        raise sim.terminated(sim.insts[me.fmu])
    if code == UNSETTLED:
        raise sim.unsettled()
    if code == STEP_TOO_SMALL:
        raise Diverged(me.t, "DOP853", math.nan)
    if code == FSUM_OVERFLOW:
        raise OverflowError("intermediate overflow in fsum")
    if code == OUT_OF_MEMORY:
        raise MemoryError("the compiled Model Exchange loop found no memory for its work arrays")
