"""The Model Exchange master: a topology of native FMI 2.0 ME FMUs, integrated together.

Every FMU is instantiated as Model Exchange (fmpy's FMU2Model); the wiring, the
dependency order, the junctions (Sum blocks computed by the master) and the
parameters are the co-simulation master's (orchestrator.cosim.master.CoSimulation),
and so is the connection exchange: ``plan.execute`` sets the inputs and reads
the outputs in ModelStructure order wherever derivatives, event indicators or a
recorded row are evaluated (Sum and Reference are algebraic).

Solver: scipy's DOP853 stepper (an explicit 8th-order Runge-Kutta with dense
output), integrating all continuous states together, interval by interval from
one event to the next. Between two 10 kHz time events the loop is a smooth ODE
with held discrete inputs and nothing stiff at the 0.1 ms scale, so a
high-order explicit method reaches rtol 1e-9 in a few steps per interval (a
0.5 s loop takes 2 to 8 s), needs no Jacobian and no linear solves, and its
dense output serves the root finding. scipy is already a dependency; CVODE
through fmpy.sundials would add a C library's BDF/Newton machinery that pays
off only for stiff systems. The same inputs give the same bits on one machine;
DOP853's stage sums are numpy matrix products, so another BLAS may change the
last digits. The first step of an interval is the last accepted step size.

Events (FMI 2.0):
- time events: the earliest nextEventTime of all FMUs (the 10 kHz samples, CgLp's
  fixed reset instants, Reference's step time) ends the interval;
- state events: after every accepted step the event indicators of all FMUs are
  compared with those at the step's start (a zero is no sign, as the FMUs' rule);
  a sign change is located by bisection on the step's dense output to
  ``ROOT_TOL`` and the event is taken at the first point found past the root;
  fmi2CompletedIntegratorStep is called after every accepted step and its
  enterEventMode honoured;
- the event iteration: every FMU enters event mode and saves its FMU state; then,
  pass after pass, each FMU is restored to that state, given the inputs of the
  last pass and asked fmi2NewDiscreteStates, and the connections are propagated
  (``plan.execute``), until a pass changes no signal, bit for bit. The native
  FMUs take a time event's sample once per instant, so the restore makes the
  pass repeatable: the fixed point is every block sampled with the other blocks'
  samples of the same instant, as the Gauss-Seidel co-simulation gives them.
  Then fmi2NewDiscreteStates is repeated while an FMU asks for it and every FMU
  enters continuous-time mode.

The recorded rows are the co-simulation's columns at the communication grid
k·step, read after the events at that time, so the metrics, writers and status of
orchestrator.run apply unchanged.
"""
from __future__ import annotations

import time as clock
from collections.abc import Callable, Mapping
from ctypes import POINTER, c_double
from typing import TYPE_CHECKING, Any

import numpy as np
from fmpy.fmi2 import FMU2Model

from ..defaults import DEFAULTS
from .fmu import Instance
from .master import CoSimulation
from ..observer.outcome import RUNAWAY_BOUND_V
from .plan import Diverged, Record, RowSink, Runaway, exchange, execute

if TYPE_CHECKING:
    from pathlib import Path

    from numpy.typing import ArrayLike

    from ..topologies import Overrides, Topology

RTOL, ATOL = DEFAULTS["rtol"], DEFAULTS["atol"]
"""Default relative and absolute tolerances of DOP853 (states in the FMUs' units)."""
ROOT_TOL = 1e-14      # [s] width of the bracket a state event is located to
SAME_TIME = 1e-9      # a time event within SAME_TIME * step of a grid point is at the grid point
MAX_PASSES = 50       # event-iteration passes before the loop is called unsettled


class EventLoopUnsettled(Exception):
    """The event iteration found no fixed point (a discrete algebraic loop)."""


class MeInstance(Instance):
    """An instantiated Model Exchange FMU: its continuous states and event indicators."""

    fmu_class = FMU2Model
    interface = "modelExchange"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.nx = self.description.numberOfContinuousStates
        self.nz = self.description.numberOfEventIndicators
        self._x, self._dx, self._z = np.zeros(self.nx), np.zeros(self.nx), np.zeros(self.nz)
        self._px, self._pdx, self._pz = (_ptr(a) for a in (self._x, self._dx, self._z))

    def put(self, t: float, x: ArrayLike) -> None:
        """fmi2SetTime and fmi2SetContinuousStates (x: this FMU's slice)."""
        self.fmu.setTime(t)
        if self.nx:
            self._x[:] = x
            self.fmu.setContinuousStates(self._px, self.nx)

    def states(self) -> np.ndarray:
        if self.nx:
            self.fmu.getContinuousStates(self._px, self.nx)
        return self._x.copy()

    def derivatives(self) -> np.ndarray:
        if self.nx:
            self.fmu.getDerivatives(self._pdx, self.nx)
        return self._dx

    def indicators(self) -> np.ndarray:
        if self.nz:
            self.fmu.getEventIndicators(self._pz, self.nz)
        return self._z


class MeSimulation(CoSimulation):
    """A topology of ME FMUs, ready to ``run``; ``rtol``/``atol`` are DOP853's."""

    instance_class = MeInstance

    def __init__(self, topology: Topology, fmu_paths: Mapping[str, str | Path], overrides: Overrides | None = None,
                 rtol: float = RTOL, atol: float = ATOL, logging: bool = False) -> None:
        super().__init__(topology, fmu_paths, mode="gauss-seidel", junctions=True,
                         overrides=overrides, logging=logging)
        self.rtol, self.atol = float(rtol), float(atol)
        self.insts = list(self.instances.values())
        ends = np.cumsum([0] + [i.nx for i in self.insts])
        self.cuts = list(zip(ends[:-1], ends[1:]))
        self.events = 0                                   # event iterations after initialisation
        self.solver = {"method": "scipy DOP853 (explicit Runge-Kutta 8(5,3)), event to event",
                       "rtol": self.rtol, "atol": self.atol, "root_tolerance_s": ROOT_TOL,
                       "event_iteration": "restore-and-repeat passes to a fixed point"}

    # --- the model as an ODE ------------------------------------------------------------
    def _at(self, t, x):
        """Time and states into every FMU, then the connections (inputs set, outputs read)."""
        for inst, (a, b) in zip(self.insts, self.cuts):
            inst.put(t, x[a:b])
        execute(self._plan, self._sig)

    def _rhs(self, t, x):
        """dx/dt of all FMUs at (t, x), the connections evaluated first."""
        self._at(t, x)
        return np.concatenate([inst.derivatives() for inst in self.insts])

    def _indicators(self, t, x):
        self._at(t, x)
        return np.concatenate([inst.indicators() for inst in self.insts])

    def _states(self):
        return np.concatenate([inst.states() for inst in self.insts])

    # --- events ---------------------------------------------------------------------------
    def _event_iteration(self):
        """fmi2NewDiscreteStates to a fixed point of the connections (module docstring); the
        FMUs are in event mode; sets self.next_event (inf: none)."""
        saved = [inst.call(inst.fmu.getFMUstate) for inst in self.insts]
        try:
            for _ in range(MAX_PASSES):
                before = list(self._sig)
                for inst, state in zip(self.insts, saved):
                    inst.call(inst.fmu.setFMUstate, state)
                infos = self._new_discrete_states()
                if _same(self._sig, before):
                    break
            else:
                raise EventLoopUnsettled(f"event iteration at t = {self.time:.9g} s found no fixed point "
                                         f"in {MAX_PASSES} passes (a discrete algebraic loop)")
        finally:
            for inst, state in zip(self.insts, saved):
                inst.fmu.freeFMUstate(state)
        while any(info[0] for info in infos):              # an FMU asks for another iteration
            infos = self._new_discrete_states()
        times = [info[5] for info in infos if info[4]]
        self.next_event = min(times) if times else np.inf

    def _new_discrete_states(self):
        """One pass: the inputs of ``self._sig`` set (no output read: the restored FMUs' outputs
        are the ones before the event), fmi2NewDiscreteStates on every FMU, the connections
        propagated; the FMUs' event infos."""
        exchange(self._inputs, self._sig)
        infos = [inst.call(inst.fmu.newDiscreteStates) for inst in self.insts]
        if any(info[1] for info in infos):
            raise self.insts[[i[1] for i in infos].index(True)].failure("terminateSimulation requested")
        execute(self._plan, self._sig)
        return infos

    def _event(self, t, x):
        """An event at t (states x): event mode, the iteration, continuous-time mode; the states after."""
        self.time = t
        self._at(t, x)
        for inst in self.insts:
            inst.call(inst.fmu.enterEventMode)
        self.events += 1
        self._event_iteration()
        for inst in self.insts:
            inst.call(inst.fmu.enterContinuousTimeMode)
        return self._states()

    def _initialize(self):
        """Initialisation mode with the connections propagated, then the event iteration at 0."""
        for inst in self.insts:
            inst.call(inst.fmu.setupExperiment, startTime=0.0)
            inst.call(inst.fmu.enterInitializationMode)
        execute(self._plan, self._sig)
        for inst in self.insts:
            inst.call(inst.fmu.exitInitializationMode)      # ME: now in event mode
        self.time = 0.0
        self._event_iteration()
        for inst in self.insts:
            inst.call(inst.fmu.enterContinuousTimeMode)
        self.x = self._states()

    # --- integration ----------------------------------------------------------------------
    def _communicate(self, plan, sig, t):
        """The row at grid time t: the events due at t first (CoSimulation._loop's hook)."""
        if abs(self.next_event - t) <= SAME_TIME * self._step and t > 0.0:
            self.x = self._event(t, self.x)
        elif t > 0.0:
            self._at(t, self.x)
        sig[:] = self._sig

    def _advance(self, plan, t, step):
        """From grid time t to t + step: intervals between events, the events inside handled."""
        end = (round(t / step) + 1) * step
        while self.time < end:
            target = self.next_event if self.next_event < end - SAME_TIME * step else end
            t_stop, x, event = self._interval(target)
            self.x = x
            if t_stop < end:
                self.x = self._event(t_stop, x)          # a state event or a time event inside
            else:
                self.time = end                          # the grid point's events: _communicate
                if event and abs(self.next_event - end) > SAME_TIME * step:
                    self.next_event = end                # a step event asked for at the grid point

    def _interval(self, target):
        """DOP853 from self.time towards ``target``; (time, states, event) where it stopped: past
        a root of an indicator, at a step event asked by an FMU (event True), or at target."""
        from scipy.integrate import DOP853  # here, not at the top: importing it takes 0.3 s, which CS runs need not pay
        t0, x0 = self.time, self.x
        if not len(x0):
            self._at(target, x0)
            return target, x0, self._completed()
        first = min(self._h, target - t0)
        solver = DOP853(self._rhs, t0, x0, target, rtol=self.rtol, atol=self.atol, first_step=first)
        z_old = self._indicators(t0, x0)
        while solver.status == "running":
            solver.step()
            if solver.status == "failed":
                raise Diverged(solver.t, "DOP853", float("nan"))
            self._h = max(solver.step_size, 1e-15) if solver.status == "running" else self._h
            z_new = self._indicators(solver.t, solver.y)
            if _crossed(z_old, z_new):
                t_root = self._root(solver.dense_output(), solver.t_old, solver.t, z_old)
                return t_root, solver.dense_output()(t_root), True
            if self._completed():
                return solver.t, solver.y.copy(), True
            z_old = z_new
        return solver.t, solver.y.copy(), False

    def _completed(self):
        """fmi2CompletedIntegratorStep on every FMU (states set); True if one asks for an event."""
        return any([inst.call(inst.fmu.completedIntegratorStep)[0] for inst in self.insts])

    def _root(self, dense, a, b, z_old):
        """Bisection on the dense output: the first time found past the earliest sign change."""
        while b - a > ROOT_TOL:
            m = 0.5 * (a + b)
            if _crossed(z_old, self._indicators(m, dense(m))):
                b = m
            else:
                a = m
        return b

    # --- run ------------------------------------------------------------------------------
    def run(self, stop_time: float, step: float = 1e-4, bound: float = RUNAWAY_BOUND_V,
            progress: Callable[[int, int], object] | None = None, record: RowSink | None = None,
            executor: str = "auto") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Simulate [0, stop_time] (as CoSimulation.run; ``executor`` is not used); returns
        (columns, status dict) with the solver settings in the status."""
        n = int(round(stop_time / step)) + 1
        record = Record(n, len(self.slots)) if record is None else record
        self._plan, self._sig, self._step, self._h = self.plan(), [0.0] * len(self.slots), step, step
        self._inputs = [c for x in self._exchanges().values() for c in x["all_in"]]
        runaway = Runaway(self.slots, self.units, bound)
        status = {"status": "ok"}
        start = clock.perf_counter()
        self._initialize()
        try:
            self._loop(self._plan, record, runaway, n, step, progress)
        except Diverged as d:
            status = {"status": "diverged", "time": d.t, "signal": d.signal, "value": d.value}
        status.update(wall_time=clock.perf_counter() - start, steps=record.count, bound=bound,
                      executor="me", interface="me", solver=self.solver, events=self.events)
        return record.columns(self.slots, step), status


def _ptr(a):
    return a.ctypes.data_as(POINTER(c_double))


def _same(a, b):
    """Equal bit for bit as signals (NaN equals NaN: a diverging loop is settled, and caught later)."""
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


def _crossed(z_old, z_new):
    """Some indicator left its strict sign (a zero is no sign, as the FMUs' rule)."""
    return bool(np.any(((z_old > 0.0) & (z_new <= 0.0)) | ((z_old < 0.0) & (z_new >= 0.0))))
