"""The compiled step executor: a master's StepPlan run by a small C loop.

Python plans (orchestrator.cosim.master builds the ``plan.StepPlan``); here the
plan becomes flat tables (``_Tables``) for step_executor.c, which
calls the FMUs' fmi2 functions through their addresses, in the Python
loop's order and with its arithmetic, so both give the same bits. The C
loop returns to Python at each chunk's end (Python commits the rows to the
record and reports progress), at a runaway (Python's ``Runaway.check``
then raises the same ``Diverged``) and at a failed FMI call (Python raises
the instance's ``failure``, as the Python loop does).

The library is compiled with the system's C compiler (``CC`` or ``cc``) by
``rdob build``, or on first use, into a cache keyed by the source's and the
flags' digest (``cache_dir()``). Without a compiler ``library()`` is None and
``CoSimulation.run(executor="auto")`` runs the Python loop.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from components.packaging.files import cache_dir, write_atomically

from .plan import Junction, RowSink, Runaway, StepPlan

if TYPE_CHECKING:
    from .fmu import Instance

SOURCE = Path(__file__).resolve().parent / "step_executor.c"
# -ffp-contract=off: no fused multiply-add, so each sum rounds as Python's does
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-fPIC", "-shared")
CHOICES = ("auto", "c", "python")

SET_REAL, GET_REAL, GET_INTEGER, JUNCTION, HELD_JUNCTION = range(5)
DONE, DIVERGED, EXCHANGE_FAILED, DO_STEP_FAILED = range(4)
SKIP_CALLS, SKIP_RECORD = 1, 2
PROGRESS_EVERY = 1000
KINDS = {"fmi2SetReal": SET_REAL, "fmi2GetReal": GET_REAL, "fmi2GetInteger": GET_INTEGER}


class ExecutorUnavailable(RuntimeError):
    """``executor="c"`` was asked for, and the C executor cannot be built here."""


class _Stage(ctypes.Structure):
    """step_executor.c's ``Stage``: one Exchange or Junction."""
    _fields_ = [("kind", ctypes.c_int), ("n", ctypes.c_int), ("function", ctypes.c_void_p),
                ("component", ctypes.c_void_p), ("vrs", ctypes.c_void_p), ("count", ctypes.c_size_t),
                ("values", ctypes.c_void_p), ("index", ctypes.c_void_p), ("slot", ctypes.c_void_p),
                ("sign", ctypes.c_void_p), ("n_out", ctypes.c_int), ("out", ctypes.c_void_p),
                ("last", ctypes.c_void_p)]


class _Plan(ctypes.Structure):
    """step_executor.c's ``Plan``: the stages, the doSteps, the signals and the runaway bound."""
    _fields_ = [("n_stages", ctypes.c_int), ("stages", ctypes.POINTER(_Stage)), ("n_steps", ctypes.c_int),
                ("do_step", ctypes.c_void_p), ("component", ctypes.c_void_p), ("n_sig", ctypes.c_int),
                ("sig", ctypes.c_void_p), ("n_volts", ctypes.c_int), ("volts", ctypes.c_void_p),
                ("bound", ctypes.c_double), ("h", ctypes.c_double), ("n", ctypes.c_longlong),
                ("flags", ctypes.c_int), ("limit", ctypes.c_void_p)]


def _target(stem, sources, flags):
    digest = hashlib.sha256(b"".join(src.read_bytes() for src in sources) + " ".join(flags).encode()).hexdigest()[:16]
    return cache_dir() / f"{stem}-{digest}.so"


def compile_executor() -> Path | None:
    """The compiled library's path, compiled now if the cache lacks it; None without a
    C compiler (or off Linux), or if the compile fails."""
    return compile_library("step_executor", (SOURCE,))


def compile_library(stem: str, sources: tuple[Path, ...], libraries: tuple[str, ...] = ()) -> Path | None:
    """``sources[0]`` (which may include the others: all of them are in the digest) compiled with
    CFLAGS into the cache as <stem>-<digest>.so, linked with ``libraries``; None as compile_executor."""
    target = _target(stem, sources, CFLAGS + libraries)
    if target.exists():
        return target
    cc = shutil.which(os.environ.get("CC", "cc"))
    if sys.platform != "linux" or cc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        built = Path(tmp) / target.name
        try:
            result = subprocess.run([cc, *CFLAGS, str(sources[0]), "-o", str(built), *libraries],
                                    capture_output=True, text=True)
        except OSError:
            return None
        if result.returncode != 0:
            return None
        data = built.read_bytes()
    try:
        write_atomically(target, data)           # atomic: concurrent runs may compile too
    except OSError:                              # an unwritable cache: use a private copy
        target = Path(tempfile.mkdtemp(prefix="rdob-executor-")) / target.name
        target.write_bytes(data)
    return target


_LIBRARY = []


def library() -> ctypes.CDLL | None:
    """The loaded executor (ctypes.CDLL: the GIL is released while it runs, as pythonfmu's
    runtime needs), or None when it cannot be built."""
    if not _LIBRARY:
        path = compile_executor()
        lib = None
        if path is not None:
            lib = ctypes.CDLL(str(path))
            lib.rdob_execute.restype = ctypes.c_longlong
            lib.rdob_execute.argtypes = (ctypes.POINTER(_Plan), ctypes.c_longlong, ctypes.c_longlong,
                                         ctypes.c_void_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))
        _LIBRARY.append(lib)
    return _LIBRARY[0]


def choose(executor: str, load: Callable[[], ctypes.CDLL | None] | None = None,
           what: str = "the C step executor") -> str:
    """'c' or 'python' for an ``executor`` argument ('auto' takes C when ``load()``, default
    ``library``, can build it; ``what`` names the compiled loop in the error)."""
    if executor not in CHOICES:
        raise ValueError(f"executor '{executor}' is not one of {', '.join(CHOICES)}")
    if executor == "python":
        return "python"
    if (load or library)() is None:
        if executor == "c":
            raise ExecutorUnavailable(f"{what} needs a C compiler (set CC or install cc); "
                                      "use executor 'python' or 'auto'")
        return "python"
    return "c"


def _address(fn):
    return ctypes.cast(fn, ctypes.c_void_p).value


class _Tables:
    """A StepPlan as the C loop's tables; holds every array the C side points into.

    ``noop``: every FMI function is the library's no-op of the same signature, and
    ``flags`` SKIP_CALLS / SKIP_RECORD leave out the calls or the recording; both
    are for the benchmark's split of a step (benchmarks/bench_executor.py)."""

    def __init__(self, lib, plan, n_sig, runaway, step, n, noop=False, flags=0):
        self.keep, self.flags = [], flags
        self.sig = np.zeros(n_sig)       # before the stages: a Real exchange may point into it
        self.entries = []                # per stage: the plan.Exchange, or None for a junction
        stages = []
        exchanges = list(plan.free)
        for stage in plan.ordered:
            exchanges += [stage] if type(stage) is Junction else stage
        exchanges += plan.late
        for item in exchanges:
            stages.append(self._junction(item) if type(item) is Junction else self._exchange(item, lib, noop))
            self.entries.append(None if type(item) is Junction else item)
        self.stages = (_Stage * max(len(stages), 1))(*stages)
        do_step = lib.rdob_noop_do_step if noop else None
        self.do_step = (ctypes.c_void_p * max(len(plan.steps), 1))(
            *[_address(do_step or s.function) for s in plan.steps])
        self.components = (ctypes.c_void_p * max(len(plan.steps), 1))(*[s.component.value for s in plan.steps])
        self.names = [s.name for s in plan.steps]
        self.start(runaway, step, n)

    def start(self, runaway: Runaway, step: float, n: int) -> None:
        """Ready for a run of n points at ``step`` within ``runaway``'s bound, the signals at 0 as in new
        tables (``tables_for`` keeps a plan's tables for its next run)."""
        self.sig[:] = 0.0
        self.volts = (ctypes.c_int * max(len(runaway.volts), 1))(*runaway.volts)
        self.limit = np.full(max(len(self.sig), 1), np.inf)      # |signal| < limit: Runaway's condition by slot
        self.limit[list(runaway.volts)] = float(runaway.bound)
        self.plan = _Plan(len(self.entries), self.stages, len(self.names), ctypes.addressof(self.do_step),
                          ctypes.addressof(self.components), len(self.sig), self.sig.ctypes.data,
                          len(runaway.volts), ctypes.addressof(self.volts), float(runaway.bound), float(step), n,
                          self.flags, self.limit.ctypes.data)

    def _ints(self, values):
        array = (ctypes.c_int * max(len(values), 1))(*values)
        self.keep.append(array)
        return ctypes.addressof(array)

    def _exchange(self, ex, lib, noop):
        kind = KINDS[ex.function.__name__]
        function = getattr(lib, {SET_REAL: "rdob_noop_set_real", GET_REAL: "rdob_noop_get_real",
                                 GET_INTEGER: "rdob_noop_get_integer"}[kind]) if noop else ex.function
        first = ex.pairs[0][1] if ex.pairs else 0
        if kind != GET_INTEGER and list(ex.pairs) == [(i, first + i) for i in range(ex.count.value)]:
            # every value of the call is a run of consecutive signals: the FMU reads or writes them in the
            # signal array itself, and the loop copies nothing (no pairs)
            return _Stage(kind, 0, _address(function), ex.component.value, ctypes.addressof(ex.vrs), ex.count.value,
                          self.sig.ctypes.data + first * self.sig.itemsize, None, None, None, 0, None, None)
        return _Stage(kind, len(ex.pairs), _address(function), ex.component.value, ctypes.addressof(ex.vrs),
                      ex.count.value, ctypes.addressof(ex.values), self._ints([i for i, _ in ex.pairs]),
                      self._ints([s for _, s in ex.pairs]), None, 0, None, None)

    def _junction(self, j):
        signs = (ctypes.c_double * max(len(j.terms), 1))(*[float(sign) for sign, _ in j.terms])
        last = (ctypes.c_double * max(len(j.last), 1))(*j.last)
        self.keep += [signs, last]
        return _Stage(HELD_JUNCTION if j.held else JUNCTION, len(j.terms), None, None, None, 0, None, None,
                      self._ints([slot for _, slot in j.terms]), ctypes.addressof(signs), len(j.outputs),
                      self._ints(list(j.outputs)), ctypes.addressof(last))


_KEPT: dict[int, tuple[StepPlan, _Tables]] = {}
"""id(plan) -> (plan, its tables), of the last few plans run (the plan held, so its id is not reused)."""
KEPT_MAX = 8


def tables_for(lib: ctypes.CDLL, plan: StepPlan, width: int, runaway: Runaway, step: float, n: int) -> _Tables:
    """The C loop's tables of ``plan`` for a run of n points: those of its last run, started anew, for a plan
    run before (a sweep's master keeps its plan across points: CoSimulation.run), else new ones. A plan
    with held (Jacobi) junctions gets new tables each time: their inputs of the previous step are state."""
    if any(type(stage) is Junction and stage.held for stage in plan.ordered):
        return _Tables(lib, plan, width, runaway, step, n)
    kept = _KEPT.get(id(plan))
    if kept is None or kept[0] is not plan or len(kept[1].sig) != width:
        while len(_KEPT) >= KEPT_MAX:
            del _KEPT[next(iter(_KEPT))]
        kept = _KEPT[id(plan)] = (plan, _Tables(lib, plan, width, runaway, step, n))
    else:
        kept[1].start(runaway, step, n)
    return kept[1]


def run_c(plan: StepPlan, width: int, record: RowSink, runaway: Runaway, n: int, step: float,
          progress: Callable[[int, int], object] | None, instances: Mapping[str, Instance], noop: bool = False,
          flags: int = 0) -> None:
    """Run the n communication points of ``plan`` in the C executor, filling ``record``
    (its ``buffer()`` rows of ``width`` signals, handed back by ``commit``); raises
    plan.Diverged and the ``instances``' FMUError exactly where the Python loop
    (master.CoSimulation) does."""
    lib = library()
    tables = _Tables(lib, plan, width, runaway, step, n, noop, flags) if noop or flags else \
        tables_for(lib, plan, width, runaway, step, n)
    code, which = ctypes.c_int(DONE), ctypes.c_int(-1)

    def execute(k: int, end: int, rows: np.ndarray) -> tuple[int, int]:
        done = lib.rdob_execute(ctypes.byref(tables.plan), k, end, rows.ctypes.data, ctypes.byref(code),
                                ctypes.byref(which))
        return done, code.value
    code_value, k = run_chunks(n, width, record, progress, execute)
    if code_value == DIVERGED:
        runaway.check((k - 1) * step, tables.sig.tolist())
        raise AssertionError("the C executor saw a runaway that plan.Runaway does not")
    if code_value == EXCHANGE_FAILED:
        ex = tables.entries[which.value]
        raise ex.instance.failure(f"{ex.function.__name__} failed")
    if code_value == DO_STEP_FAILED:
        raise instances[tables.names[which.value]].failure("fmi2DoStep failed")


def run_chunks(n: int, width: int, record: RowSink, progress: Callable[[int, int], object] | None,
               execute: Callable[[int, int, np.ndarray], tuple[int, int]]) -> tuple[int, int]:
    """Communication points 0 .. n-1 by ``execute(k, end, rows)`` (a compiled loop: it fills
    rows[:done] with the signals of k .. end-1 and returns (done, code)), chunk by chunk into
    ``record`` (its ``buffer()`` rows of ``width`` signals, handed back by ``commit``), with
    ``progress(k, n)`` where the Python loop calls it; (the code that ended it, the next k)."""
    code, k = DONE, 0
    while k < n and code == DONE:
        buf = record.buffer()
        if not len(buf):
            raise RuntimeError(f"the record has no room for sample {k} of {n}")
        direct = isinstance(buf, np.ndarray) and buf.dtype == np.float64 and buf.flags.c_contiguous \
            and buf.ndim == 2 and buf.shape[1] == width
        rows = buf if direct else np.empty((len(buf), width))    # any other buffer gets a copy
        i = 0
        while i < len(rows) and k < n and code == DONE:
            end = min(n, k + len(rows) - i)
            if progress is not None:                 # return where progress(k) is due: k % 1000 == 0
                end = min(end, -(-k // PROGRESS_EVERY) * PROGRESS_EVERY + 1)
            done, code = execute(k, end, rows[i:])
            i, k = i + done, k + done
            if progress is not None and code == DONE and (k - 1) % PROGRESS_EVERY == 0:
                progress(k - 1, n)
        if not direct:
            buf[:i] = rows[:i]
        record.commit(i)
    return code, k
