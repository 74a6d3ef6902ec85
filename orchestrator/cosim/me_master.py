"""The Model Exchange master: a topology of native FMI 2.0 ME FMUs, integrated together.

Every FMU is instantiated as Model Exchange (fmpy's FMU2Model); the wiring, the
dependency order, the junctions (Sum blocks computed by the master) and the
parameters are the co-simulation master's (orchestrator.cosim.master.CoSimulation),
and so is the connection exchange: ``plan.execute`` sets the inputs and reads
the outputs in ModelStructure order wherever derivatives, event indicators or a
recorded row are evaluated (Sum and Reference are algebraic).

Solver: DOP853 (an explicit 8th-order Runge-Kutta with dense output, ``Dop853``
below), integrating all continuous states together, interval by interval from
one event to the next. Between two 10 kHz time events the loop is a smooth ODE
with held discrete inputs and nothing stiff at the 0.1 ms scale, so a
high-order explicit method reaches rtol 1e-9 in a few steps per interval, needs
no Jacobian and no linear solves, and its dense output serves the root finding.
CVODE (fmpy.sundials) restarts at order 1 at every event, 10 000 times a second
here: measured with the plant's linear part as seven continuous states, it took
2.4 to 3.2 times as long at the same tolerances and was 1e-7 from the
co-simulation where DOP853 was 1e-11 (docs/model-exchange.md). The
stepper is Hairer's tableau (orchestrator.cosim.dop853_tableau, scipy's numbers) with
the stage sums written out in a fixed order instead of scipy's np.dot, so the same
inputs give the same bits under every BLAS kernel. The first step of an interval is
the last accepted step size.

This module is the reference loop (``executor="python"``); orchestrator.cosim.me_executor
runs the same operations in C over the FMUs' fmi2 functions, to the same bits, and is
what ``run`` takes by default where a C compiler is there.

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

import math
import time as clock
from collections.abc import Callable, Mapping
from ctypes import POINTER, c_double, c_longlong
from typing import TYPE_CHECKING, Any

import numpy as np
from fmpy.fmi2 import FMU2Model
from ..defaults import DEFAULTS
from . import dop853_tableau as tableau, me_executor
from .fmu import Instance
from .master import CoSimulation
from ..observer.outcome import RUNAWAY_BOUND_V
from .plan import Diverged, EventLoopUnsettled, Record, RowSink, Runaway, exchange, execute

if TYPE_CHECKING:
    from pathlib import Path

    from numpy.typing import ArrayLike

    from ..topologies import Overrides, Topology

RTOL, ATOL = DEFAULTS["rtol"], DEFAULTS["atol"]
"""Default relative and absolute tolerances of DOP853 (states in the FMUs' units)."""
ROOT_TOL = 1e-14      # [s] width of the bracket a state event is located to
SAME_TIME = 1e-9      # a time event within SAME_TIME * step of a grid point is at the grid point
MAX_PASSES = 50       # event-iteration passes before the loop is called unsettled


SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
"""Step-size control of DOP853 (Hairer, Norsett & Wanner, Sec. II.4 and II.5; the values scipy uses)."""


def _combination(coefficients, stages):
    """sum_j c_j K_j, the terms added one by one in the order of j (zero coefficients skipped):
    elementwise IEEE products and sums, no BLAS, so the bits do not depend on the kernel."""
    total = None
    for c, k in zip(coefficients, stages):
        if c == 0.0:
            continue
        if total is None:
            total = c * k                    # a new array: the sums below are in place
        else:
            total += c * k
    return total if total is not None else np.zeros_like(stages[0])


class Dop853:
    """DOP853, the explicit Runge-Kutta 8(5,3) pair of Dormand and Prince with its 7th-order dense
    output (Hairer, Norsett & Wanner, Sec. II.5; the tableau of dop853_tableau, scipy's error norm),
    from ``t0`` towards ``t_bound``. Every stage sum is ``_combination``'s fixed-order sum and every
    norm an exactly rounded ``math.fsum``, so the bits are the same under every BLAS kernel (scipy's
    DOP853 forms the same sums with np.dot); the step factor err^(-1/8) is three correctly rounded
    square roots."""

    A, B, C = tableau.A, tableau.B, tableau.C
    STAGES = tableau.N_STAGES

    def __init__(self, fun: Callable[[float, np.ndarray], np.ndarray], t0: float, y0: np.ndarray, t_bound: float,
                 rtol: float, atol: float, first_step: float) -> None:
        self.fun, self.t, self.y, self.t_bound = fun, float(t0), np.array(y0, dtype=float), float(t_bound)
        self.rtol, self.atol, self.h_abs = rtol, atol, float(first_step)
        self.f = np.array(fun(self.t, self.y), dtype=float)
        self.t_old = self.y_old = self.K = None
        self.step_size = None
        self.status = "running" if self.t < self.t_bound else "finished"

    def step(self) -> None:
        """One accepted step (status 'failed' if the step size fell below 10 ulp of t)."""
        t, y = self.t, self.y
        min_step = 10.0 * (math.nextafter(t, math.inf) - t)
        h_abs, rejected = max(self.h_abs, min_step), False
        while True:
            if h_abs < min_step:
                self.status = "failed"
                return
            t_new = min(t + h_abs, self.t_bound)
            h = h_abs = t_new - t                        # the step taken, clipped at t_bound
            K = [self.f]
            for s in range(1, self.STAGES):
                K.append(np.array(self.fun(t + self.C[s] * h, y + _combination(self.A[s, :s], K) * h), dtype=float))
            y_new = y + h * _combination(self.B, K)
            f_new = np.array(self.fun(t_new, y_new), dtype=float)
            K.append(f_new)
            scale = self.atol + np.maximum(np.abs(y), np.abs(y_new)) * self.rtol
            error = self._error_norm(K, h, scale)
            if error < 1.0:
                factor = MAX_FACTOR if error == 0.0 else min(MAX_FACTOR, SAFETY / _eighth_root(error))
                h_abs *= min(1.0, factor) if rejected else factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY / _eighth_root(error))
            rejected = True
        self.t_old, self.y_old, self.K, self.h = t, y, K, h
        self.t, self.y, self.f, self.h_abs, self.step_size = t_new, y_new, f_new, h_abs, h
        if t_new >= self.t_bound:
            self.status = "finished"

    def _error_norm(self, K, h, scale):
        err5 = (_combination(tableau.E5, K) / scale).tolist()
        err3 = (_combination(tableau.E3, K) / scale).tolist()
        e5, e3 = math.fsum(v * v for v in err5), math.fsum(v * v for v in err3)
        if e5 == 0.0 and e3 == 0.0:
            return 0.0
        return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * len(err5))

    def dense_output(self) -> Callable[[float], np.ndarray]:
        """The last step's 7th-order interpolant y(t), t in [t_old, t] (three more stages)."""
        K, h, t0, y0 = list(self.K), self.h, self.t_old, self.y_old
        for s in range(self.STAGES + 1, tableau.N_STAGES_EXTENDED):
            K.append(np.array(self.fun(t0 + self.C[s] * h, y0 + _combination(tableau.A[s, :s], K) * h), dtype=float))
        delta = self.y - y0
        F = [delta, h * K[0] - delta, 2.0 * delta - h * (self.f + K[0])]
        F += [h * _combination(d, K) for d in tableau.D]

        def at(t: float) -> np.ndarray:
            x = (t - t0) / h
            y = np.zeros_like(y0)
            for i, f in enumerate(reversed(F)):
                y = (y + f) * (x if i % 2 == 0 else 1.0 - x)
            return y + y0
        return at


def _eighth_root(v):
    """v^(1/8) by three square roots: correctly rounded each, unlike a libm pow that may differ by CPU."""
    return math.sqrt(math.sqrt(math.sqrt(v)))


class MeInstance(Instance):
    """An instantiated Model Exchange FMU: its continuous states and event indicators."""

    fmu_class = FMU2Model
    interface = "modelExchange"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.log_count = c_longlong(0)      # ``logged``, where the compiled loop reads it before each call
        super().__init__(*args, **kwargs)
        self.nx = self.description.numberOfContinuousStates
        self.nz = self.description.numberOfEventIndicators
        self._x, self._dx, self._z = np.zeros(self.nx), np.zeros(self.nx), np.zeros(self.nz)
        self._px, self._pdx, self._pz = (_ptr(a) for a in (self._x, self._dx, self._z))

    def _log(self, status: int, category: bytes | None, message: bytes | None) -> None:
        super()._log(status, category, message)
        self.log_count.value = self.logged

    def put(self, t: float, x: ArrayLike) -> None:
        """fmi2SetTime and fmi2SetContinuousStates (x: this FMU's slice)."""
        self.call(self.fmu.setTime, t)
        if self.nx:
            self._x[:] = x
            self.call(self.fmu.setContinuousStates, self._px, self.nx)

    def states(self) -> np.ndarray:
        if self.nx:
            self.call(self.fmu.getContinuousStates, self._px, self.nx)
        return self._x.copy()

    def derivatives(self) -> np.ndarray:
        if self.nx:
            self.call(self.fmu.getDerivatives, self._pdx, self.nx)
        return self._dx

    def indicators(self) -> np.ndarray:
        if self.nz:
            self.call(self.fmu.getEventIndicators, self._pz, self.nz)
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
        self.solver = {"method": "DOP853 (explicit Runge-Kutta 8(5,3)), fixed-order stage sums, event to event",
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
                raise self.unsettled()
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
            raise self.terminated(self.insts[[i[1] for i in infos].index(True)])
        execute(self._plan, self._sig)
        return infos

    def unsettled(self) -> EventLoopUnsettled:
        """The error of an event iteration at self.time without a fixed point."""
        return EventLoopUnsettled(f"event iteration at t = {self.time:.9g} s found no fixed point "
                                  f"in {MAX_PASSES} passes (a discrete algebraic loop)")

    @staticmethod
    def terminated(inst: MeInstance) -> Exception:
        """The error of an FMU whose fmi2NewDiscreteStates asked to terminate."""
        return inst.failure("terminateSimulation requested")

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
        t0, x0 = self.time, self.x
        if not len(x0):
            self._at(target, x0)
            return target, x0, self._completed()
        first = min(self._h, target - t0)
        solver = Dop853(self._rhs, t0, x0, target, rtol=self.rtol, atol=self.atol, first_step=first)
        z_old = self._indicators(t0, x0)
        while solver.status == "running":
            solver.step()
            if solver.status == "failed":
                raise Diverged(solver.t, "DOP853", float("nan"))
            self._h = max(solver.step_size, 1e-15) if solver.status == "running" else self._h
            z_new = self._indicators(solver.t, solver.y)
            if _crossed(z_old, z_new):
                dense = solver.dense_output()
                t_root = self._root(dense, solver.t_old, solver.t, z_old)
                return t_root, dense(t_root), True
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
        """Simulate [0, stop_time] (as CoSimulation.run); returns (columns, status dict) with the
        solver settings in the status. ``executor``: 'c' (the compiled loop, orchestrator.cosim.me_executor),
        'python' (this module's loop, the reference) or 'auto' (C when a C compiler is there); both give
        the same bits, and the status says which ran."""
        which = me_executor.choose(executor)
        n = int(round(stop_time / step)) + 1
        record = Record(n, len(self.slots)) if record is None else record
        self._plan, self._sig, self._step, self._h = self.plan(), [0.0] * len(self.slots), step, step
        self._inputs = [c for x in self._exchanges().values() for c in x["all_in"]]
        runaway = Runaway(self.slots, self.units, bound)
        status = {"status": "ok"}
        start = clock.perf_counter()
        self._initialize()
        try:
            if which == "c":
                me_executor.run_c(self, record, runaway, n, step, progress)
            else:
                self._loop(self._plan, record, runaway, n, step, progress)
        except Diverged as d:
            status = {"status": "diverged", "time": d.t, "signal": d.signal, "value": d.value}
        status.update(wall_time=clock.perf_counter() - start, steps=record.count, bound=bound,
                      executor=which, interface="me", solver=self.solver, events=self.events)
        return record.columns(self.slots, step), status


def _ptr(a):
    return a.ctypes.data_as(POINTER(c_double))


def _same(a, b):
    """Equal bit for bit as signals (NaN equals NaN: a diverging loop is settled, and caught later)."""
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


def _crossed(z_old, z_new):
    """Some indicator left its strict sign (a zero is no sign, as the FMUs' rule)."""
    return bool(np.any(((z_old > 0.0) & (z_new <= 0.0)) | ((z_old < 0.0) & (z_new >= 0.0))))
