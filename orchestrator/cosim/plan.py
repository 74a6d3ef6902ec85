"""One communication step as named data, and the small pieces that execute it.

The master (orchestrator.cosim.master) wires a topology and orders its blocks;
what one step does is then a ``StepPlan``: prepared FMI calls (``Exchange``),
junctions (signed sums the master computes itself) and doSteps, over one
flat list of signal values indexed by slot. ``Record`` keeps every step's
signals; ``Runaway`` is the divergence check. Everything here is prepared
once, so the 10 kHz loop does no lookups and no allocation.
"""
from __future__ import annotations

import ctypes
import math
import operator
from collections.abc import Iterable, Mapping, Sequence
from typing import NamedTuple, Protocol

import numpy as np


class Exchange(NamedTuple):
    """One prepared fmi2GetReal/GetInteger/SetReal of an instance (raw ctypes, preconverted arguments)."""
    function: object        # the FMU's fmi2 function, without fmpy's argument conversion
    component: object       # c_void_p of the instance
    vrs: object             # c_uint array of value references
    count: object           # c_size_t
    values: object          # c_double/c_int array the call reads or fills
    pairs: tuple            # (index in values, signal slot)
    setter: bool            # True: signals -> FMU; False: FMU -> signals
    instance: object        # orchestrator.cosim.fmu.Instance, for the failure's reason


class Junction(NamedTuple):
    """y = sum of sign * input: a Sum block computed by the master."""
    terms: tuple            # (sign, input slot)
    outputs: tuple          # output slots
    last: list              # held=True: the inputs of the previous step (Jacobi)
    held: bool


class DoStep(NamedTuple):
    function: object
    component: object
    name: str


class StepPlan(NamedTuple):
    """What each communication point does, in this order (see orchestrator.cosim.master)."""
    free: list              # Exchanges: outputs that depend on no input
    ordered: list           # Exchange lists and Junctions, in causal (or Jacobi) order
    late: list              # Exchanges: the remaining inputs
    steps: list             # DoSteps of every instance


def exchange(calls: Iterable[Exchange], sig: list[float]) -> None:
    """Run prepared FMI calls: setters copy signals in, getters copy them out."""
    for function, comp, vrs, n, values, pairs, setter, inst in calls:
        if setter:
            for i, s in pairs:
                values[i] = sig[s]
        if function(comp, vrs, n, values) > 1:
            raise inst.failure(f"{function.__name__} failed")
        if not setter:
            for i, s in pairs:
                sig[s] = values[i]


def junction(j: Junction, sig: list[float]) -> None:
    """Evaluate one junction into sig; a held (Jacobi) junction sees last step's inputs."""
    source = j.last if j.held else sig
    total = 0.0
    for sign, slot in j.terms:
        total += sign * source[slot]
    if j.held:
        for _, slot in j.terms:
            j.last[slot] = sig[slot]
    for slot in j.outputs:
        sig[slot] = total


_TRUE = ctypes.c_int(1)


def do_steps(steps: Iterable[DoStep], t: float, h: float) -> str | None:
    """fmi2DoStep on every instance; the name of the first that fails, else None."""
    c_t, c_h = ctypes.c_double(t), ctypes.c_double(h)
    for do_step, comp, name in steps:
        if do_step(comp, c_t, c_h, _TRUE) > 1:
            return name
    return None


def execute(plan: StepPlan, sig: list[float]) -> None:
    """Everything of one communication point before the doSteps."""
    exchange(plan.free, sig)
    for stage in plan.ordered:
        if type(stage) is Junction:
            junction(stage, sig)
        else:
            exchange(stage, sig)
    exchange(plan.late, sig)


class Record:
    """Every step's signals, in memory. The loop fills ``buffer()`` (a block of rows,
    here a view into the preallocated array) and hands it back with ``commit(m)``;
    a sink that streams to a file can offer the same two calls."""

    CHUNK = 1000

    def __init__(self, n: int, width: int) -> None:
        self.rows = np.zeros((n, width))
        self.count = 0

    def buffer(self) -> np.ndarray:
        return self.rows[self.count:self.count + self.CHUNK]

    def commit(self, m: int) -> None:
        self.count += m

    def columns(self, slots: Mapping[str, int], step: float) -> dict[str, np.ndarray]:
        kept = self.rows[:self.count]
        return {"time": np.arange(self.count) * step, **{port: kept[:, s] for port, s in slots.items()}}


class RowSink(Protocol):
    """The calls of ``Record`` that the loops use, which orchestrator.observer.sink.Stream offers too."""

    count: int              # rows committed so far

    def buffer(self) -> np.ndarray: ...

    def commit(self, m: int, /) -> None: ...

    def columns(self, slots: Mapping[str, int], step: float, /) -> dict[str, np.ndarray]: ...


class EventLoopUnsettled(Exception):
    """The Model Exchange event iteration found no fixed point (a discrete algebraic loop); here, not
    in me_master, so that the command line can name it without importing the ME solver."""


class Diverged(Exception):
    def __init__(self, t: float, signal: str, value: float) -> None:
        super().__init__(f"{signal} = {value} at t = {t} s")
        self.t, self.signal, self.value = t, signal, value


class Runaway:
    """The divergence check: a non-finite signal anywhere, or a voltage beyond +-bound [V]."""

    def __init__(self, slots: Mapping[str, int], units: Mapping[str, str | None], bound: float) -> None:
        self.bound = bound
        self.names = {slot: port for port, slot in slots.items()}
        self.volts = [slot for port, slot in slots.items() if units.get(port) == "V"]
        # itemgetter of 2+ slots returns a tuple: the first slot twice keeps one slot a tuple too
        self.voltages = operator.itemgetter(*self.volts, self.volts[0]) if self.volts else (lambda sig: (0.0,))

    def check(self, t: float, sig: Sequence[float]) -> None:
        total = sum(sig)                      # NaN/Inf anywhere makes the sum non-finite
        v = self.voltages(sig)
        bound = self.bound
        if not (-bound < min(v) and max(v) < bound and -math.inf < total < math.inf):
            slot = next(i for i, x in enumerate(sig) if not math.isfinite(x)
                        or (i in self.volts and not -bound < x < bound))
            raise Diverged(t, self.names[slot], sig[slot])
