"""A small FMI 2.0 Model Exchange host for the tests: fmpy's FMU2Model driven by
scipy's DOP853 stepper (rtol 1e-12, atol below every state's scale: CgLp's lead states
are ~1e-9 of x_R), the FMU's event indicators checked after every step and their
roots found by brentq on the step's dense output, fmi2CompletedIntegratorStep after
every accepted step.

Each integration segment ends at the first sign change of an indicator, at the
FMU's next time event or at the stop time; outputs on the grid are read after the
events at their time (as a co-simulation master reads them after setting inputs). At a state event the host steps just
past the root (1e-13 s, as CVODE returns a time on the far side of the root),
then runs event mode: inputs at the event time, fmi2NewDiscreteStates until no
new discrete states are needed, fmi2EnterContinuousTimeMode. Inputs are given
as a function u(t) -> {name: value} evaluated at every call, so a sine is exact.
"""
from ctypes import POINTER, c_double

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model
from scipy.integrate import DOP853
from scipy.optimize import brentq

PAST_ROOT = 1e-13     # [s]


def _ptr(a):
    return a.ctypes.data_as(POINTER(c_double))


class MeHost:
    def __init__(self, path, folder, parameters=None, inputs=None, name="me"):
        self.md = read_model_description(str(path))
        self.vrs = {v.name: v.valueReference for v in self.md.modelVariables}
        unzipped = extract(str(path), unzipdir=str(folder))
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=unzipped,
                             modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=name)
        self.inputs = inputs or (lambda t: {})
        self.nx = self.md.numberOfContinuousStates
        self.nz = self.md.numberOfEventIndicators
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        for key, value in (parameters or {}).items():
            self.set(key, value)
        self.fmu.enterInitializationMode()
        self._apply(0.0)
        self.fmu.exitInitializationMode()
        self.time = 0.0
        self.events = 0                         # event modes entered after initialisation
        self.next_time_event = np.inf
        self._event_iteration()
        self.fmu.enterContinuousTimeMode()

    # --- variables ----------------------------------------------------------------
    def set(self, name, value):
        var = next(v for v in self.md.modelVariables if v.name == name)
        if var.type == "Real":
            self.fmu.setReal([var.valueReference], [float(value)])
        elif var.type == "Integer":
            self.fmu.setInteger([var.valueReference], [int(value)])
        else:
            self.fmu.setBoolean([var.valueReference], [bool(value)])

    def get(self, name):
        var = next(v for v in self.md.modelVariables if v.name == name)
        if var.type == "Integer":
            return self.fmu.getInteger([var.valueReference])[0]
        return self.fmu.getReal([var.valueReference])[0]

    def _apply(self, t):
        for key, value in self.inputs(t).items():
            self.fmu.setReal([self.vrs[key]], [float(value)])

    def states(self):
        x = np.zeros(self.nx)
        self.fmu.getContinuousStates(_ptr(x), self.nx)
        return x

    def _at(self, t, x):
        self.fmu.setTime(t)
        if self.nx:
            x = np.ascontiguousarray(x, dtype=float)
            self.fmu.setContinuousStates(_ptr(x), self.nx)
        self._apply(t)

    def _rhs(self, t, x):
        self._at(t, x)
        dx = np.zeros(self.nx)
        self.fmu.getDerivatives(_ptr(dx), self.nx)
        return dx

    def _indicators(self, t, x):
        self._at(t, x)
        z = np.zeros(self.nz)
        if self.nz:
            self.fmu.getEventIndicators(_ptr(z), self.nz)
        return z

    # --- events -------------------------------------------------------------------
    def _event_iteration(self):
        while True:
            needed, terminate, _, _, defined, next_time = self.fmu.newDiscreteStates()
            if not needed:
                break
        self.next_time_event = next_time if defined else np.inf

    def _event(self, t, x):
        self._at(t, x)                          # states are set in continuous-time mode
        self.fmu.enterEventMode()
        self.events += 1
        self._event_iteration()
        self.fmu.enterContinuousTimeMode()
        self.time = t

    # --- simulation ---------------------------------------------------------------
    def run(self, stop, grid, outputs, rtol=1e-12, atol=1e-24):
        """Simulate to ``stop``; returns {name: values at the times in ``grid``}."""
        grid = np.asarray(grid, dtype=float)
        result = {name: np.full(len(grid), np.nan) for name in outputs}
        while self.time < stop:
            end = min(stop, self.next_time_event)
            t_end, x, state = self._segment(end, rtol, atol)
            self._record(grid, (grid >= self.time) & (grid < t_end), state, outputs, result)
            if t_end < end or t_end == self.next_time_event:
                self._event(t_end, x)               # a state, step or time event
            else:
                self.time = t_end
        final = self.states()
        self._record(grid, grid >= self.time, lambda t: final, outputs, result)   # after the events at stop
        return result

    def _segment(self, end, rtol, atol):
        """Integrate from self.time towards ``end`` step by step, calling
        fmi2CompletedIntegratorStep after each; (time, states, dense solution) where it
        stopped: past a root of an indicator, at a step event, or at ``end``."""
        t0, x0 = self.time, self.states()
        if not self.nx:                             # nothing to integrate: one step to end
            self._at(end, x0)
            enter, _ = self.fmu.completedIntegratorStep()
            return end, x0, (lambda t: x0)
        solver = DOP853(self._rhs, t0, x0, end, rtol=rtol, atol=atol)
        z_old = self._indicators(t0, x0)
        pieces = []
        while solver.status == "running":
            solver.step()
            dense, t_new = solver.dense_output(), solver.t
            pieces.append((solver.t_old, t_new, dense))
            state = _joined(pieces)
            z_new = self._indicators(t_new, solver.y)
            crossed = [i for i in range(self.nz) if _crossed(z_old[i], z_new[i])]
            if crossed:
                t_root = min(brentq(lambda t, i=i: self._indicators(t, dense(t))[i], solver.t_old, t_new,
                                    xtol=1e-16) for i in crossed)
                x = dense(t_root) + PAST_ROOT * self._rhs(t_root, dense(t_root))
                return t_root + PAST_ROOT, x, state
            self._at(t_new, solver.y)
            enter, _ = self.fmu.completedIntegratorStep()
            if enter:
                return t_new, solver.y.copy(), state
            z_old = z_new
        return solver.t, solver.y.copy(), _joined(pieces)

    def _record(self, grid, chosen, state, outputs, result):
        for k in np.flatnonzero(chosen):
            self._at(grid[k], state(grid[k]))
            for name in outputs:
                result[name][k] = self.get(name)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def _crossed(z_old, z_new):
    """An indicator left its strict sign (a zero is no sign, as the FMUs' rule)."""
    return (z_old > 0.0 and z_new <= 0.0) or (z_old < 0.0 and z_new >= 0.0)


def _joined(pieces):
    """The dense solution over the steps taken so far."""
    def at(t):
        for t_old, t_new, dense in pieces:
            if t <= t_new:
                return dense(t)
        return pieces[-1][2](t)
    return at
