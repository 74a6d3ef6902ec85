"""A small Model Exchange host for the tests: fmpy's FMU2Model (FMU3Model for an FMI 3.0
FMU: the calls differ in name only, ``_Calls``) driven by one of two solvers, the FMU's
event indicators checked after every step, fmi2CompletedIntegratorStep after every
accepted step:

- ``solver="dop853"``: scipy's DOP853 stepper (rtol 1e-12, atol below every state's
  scale: CgLp's lead states are ~1e-9 of x_R), the roots found by brentq on the step's
  dense output;
- ``solver="cvode"``: SUNDIALS CVODE (BDF, Newton with the dense linear solver) through
  fmpy's bindings (fmpy.sundials), with CVODE's own root finding on the indicators and
  the outputs read from its interpolant (CVodeGetDky). fmpy's simulate_fmu takes the
  inputs from a table and sets them only where it evaluates the indicators, which stalls
  CVODE at tight tolerances; here the inputs are set at every right-hand-side evaluation.

Each integration segment ends at the first sign change of an indicator, at the
FMU's next time event or at the stop time; outputs on the grid are read after the
events at their time (as a co-simulation master reads them after setting inputs). At a state event the host steps just
past the root (1e-13 s with DOP853; CVODE returns a time on the far side of the root),
then runs event mode: inputs at the event time, fmi2NewDiscreteStates until no
new discrete states are needed, fmi2EnterContinuousTimeMode. Inputs are given
as a function u(t) -> {name: value} evaluated at every call, so a sine is exact.
"""
from ctypes import POINTER, byref, c_double, c_int, c_long, c_void_p

import numpy as np
from fmpy import extract, read_model_description
from fmpy import sundials as sun
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Model
from fmpy.sundials.libraries import sundials_core, sundials_cvode
from scipy.integrate import DOP853
from scipy.optimize import brentq

PAST_ROOT = 1e-13     # [s]


def _ptr(a):
    return a.ctypes.data_as(POINTER(c_double))


class _Calls:
    """The Model Exchange calls of one FMI version under one name: FMI 2.0's, or FMI 3.0's
    equivalents (same arguments and results, other names)."""

    def __init__(self, fmu, version):
        self.fmu, self.v3 = fmu, version.startswith("3")
        self.derivatives = fmu.getContinuousStateDerivatives if self.v3 else fmu.getDerivatives
        self.new_discrete_states = fmu.updateDiscreteStates if self.v3 else fmu.newDiscreteStates
        self.set_real = fmu.setFloat64 if self.v3 else fmu.setReal
        self.get_real = fmu.getFloat64 if self.v3 else fmu.getReal
        self.set_integer = fmu.setInt32 if self.v3 else fmu.setInteger
        self.get_integer = fmu.getInt32 if self.v3 else fmu.getInteger

    def start(self):
        """Instantiated, the experiment starting at t = 0 (FMI 3.0 says so on entering initialisation)."""
        self.fmu.instantiate()
        if not self.v3:
            self.fmu.setupExperiment(startTime=0.0)

    def initialize(self):
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.enterInitializationMode()


REALS = ("Real", "Float64", "Float32")
INTEGERS = ("Integer", "Int32")


class MeHost:
    def __init__(self, path, folder, parameters=None, inputs=None, name="me", solver="dop853"):
        self.md = read_model_description(str(path))
        self.vrs = {v.name: v.valueReference for v in self.md.modelVariables}
        unzipped = extract(str(path), unzipdir=str(folder))
        model = FMU3Model if self.md.fmiVersion.startswith("3") else FMU2Model
        self.fmu = model(guid=self.md.guid, unzipDirectory=unzipped,
                         modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=name)
        self.calls = _Calls(self.fmu, self.md.fmiVersion)
        self.solver = solver
        self.inputs = inputs or (lambda t: {})
        self.nx = self.md.numberOfContinuousStates
        self.nz = self.md.numberOfEventIndicators
        self.calls.start()
        for key, value in (parameters or {}).items():
            self.set(key, value)
        self.calls.initialize()
        self._apply(0.0)
        self.fmu.exitInitializationMode()
        self.time = 0.0
        self.events = 0                         # event modes entered after initialisation
        self.reset_times = []                   # [s] the events after which reset_count went up, once per reset
        self.counts = {}                        # CVODE's steps and right-hand sides, summed
        self.next_time_event = np.inf
        self._event_iteration()
        self.fmu.enterContinuousTimeMode()

    # --- variables ----------------------------------------------------------------
    def set(self, name, value):
        var = next(v for v in self.md.modelVariables if v.name == name)
        if var.type in REALS:
            self.calls.set_real([var.valueReference], [float(value)])
        elif var.type in INTEGERS:
            self.calls.set_integer([var.valueReference], [int(value)])
        else:
            self.fmu.setBoolean([var.valueReference], [bool(value)])

    def get(self, name):
        var = next(v for v in self.md.modelVariables if v.name == name)
        if var.type in INTEGERS:
            return self.calls.get_integer([var.valueReference])[0]
        return self.calls.get_real([var.valueReference])[0]

    def _apply(self, t):
        for key, value in self.inputs(t).items():
            self.calls.set_real([self.vrs[key]], [float(value)])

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
        self.calls.derivatives(_ptr(dx), self.nx)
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
            needed, terminate, _, _, defined, next_time = self.calls.new_discrete_states()
            if not needed:
                break
        self.next_time_event = next_time if defined else np.inf

    def _event(self, t, x):
        self._at(t, x)                          # states are set in continuous-time mode
        self.fmu.enterEventMode()
        self.events += 1
        counted = "reset_count" in self.vrs
        before = self.get("reset_count") if counted else 0
        self._event_iteration()
        if counted:
            self.reset_times += [t] * (self.get("reset_count") - before)
        self.fmu.enterContinuousTimeMode()
        self.time = t

    # --- simulation ---------------------------------------------------------------
    def run(self, stop, grid, outputs, rtol=1e-12, atol=1e-24):
        """Simulate to ``stop``; returns {name: values at the times in ``grid``}."""
        grid = np.asarray(grid, dtype=float)
        result = {name: np.full(len(grid), np.nan) for name in outputs}
        segment = self._cvode_segment if self.solver == "cvode" else self._segment
        while self.time < stop:
            end = min(stop, self.next_time_event)
            t_end, x, state = segment(end, rtol, atol, grid)
            self._record(grid, (grid >= self.time) & (grid < t_end), state, outputs, result)
            if t_end < end or t_end == self.next_time_event:
                self._event(t_end, x)               # a state, step or time event
            else:
                self.time = t_end
        final = self.states()
        self._record(grid, grid >= self.time, lambda t: final, outputs, result)   # after the events at stop
        return result

    def _segment(self, end, rtol, atol, grid):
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

    def _cvode_segment(self, end, rtol, atol, grid):
        """As ``_segment`` with CVODE (CV_ONE_STEP to the stop time ``end``, its root finding
        on the indicators); the states at the grid points inside are taken from CVODE's
        interpolant after each step, so ``state`` answers for those times only."""
        t0, x0 = self.time, self.states()
        if not self.nx:
            return self._segment(end, rtol, atol, grid)
        with _Cvode(self, t0, x0, end, rtol, atol) as cvode:
            at, t_old = {}, t0
            while True:
                flag, t_new = cvode.step()
                for t in grid[(grid >= t_old) & (grid <= t_new)]:
                    at[float(t)] = cvode.interpolate(t)
                x = cvode.yv.copy()
                if flag == sun.CV_ROOT_RETURN:
                    return t_new, x, at.__getitem__
                self._at(t_new, x)
                enter, _ = self.fmu.completedIntegratorStep()
                if enter or t_new >= end:
                    return t_new, x, at.__getitem__
                t_old = t_new

    def _record(self, grid, chosen, state, outputs, result):
        for k in np.flatnonzero(chosen):
            self._at(grid[k], state(grid[k]))
            for name in outputs:
                result[name][k] = self.get(name)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


CV_ONE_STEP, CV_TSTOP_RETURN = 2, 1           # sundials/cvode.h
for _name, _args in (("CVodeSStolerances", [c_void_p, c_double, c_double]),
                     ("CVodeSetStopTime", [c_void_p, c_double]),
                     ("CVodeGetDky", [c_void_p, c_double, c_int, sun.N_Vector]),
                     ("CVodeGetNumRhsEvals", [c_void_p, POINTER(c_long)]),
                     ("CVodeGetNumSteps", [c_void_p, POINTER(c_long)])):
    getattr(sundials_cvode, _name).argtypes, getattr(sundials_cvode, _name).restype = _args, c_int
for _name in ("N_VDestroy", "SUNMatDestroy", "SUNLinSolFree"):
    getattr(sundials_core, _name).argtypes = [c_void_p]
sundials_core.SUNContext_Free.argtypes = [c_void_p]


class _Cvode:
    """One CVODE integration of the host's FMU from (t0, x0) to the stop time ``end``: BDF with
    Newton iterations on SUNDIALS' dense matrix and linear solver (plain C loops, no BLAS),
    the scalar tolerances rtol and atol, the indicators as root functions; the inputs are set
    at every call. ``steps`` and ``rhs_evaluations`` accumulate on the host."""

    def __init__(self, host, t0, x0, end, rtol, atol):
        self.host = host
        self.context = sun.SUNContext()
        _ok(sun.SUNContext_Create(sun.SUN_COMM_NULL, byref(self.context)), "SUNContext_Create")
        self.y = sun.N_VNew_Serial(host.nx, self.context)
        self.dky = sun.N_VNew_Serial(host.nx, self.context)
        self.yv = np.ctypeslib.as_array(sun.NV_DATA_S(self.y), (host.nx,))
        self.dkyv = np.ctypeslib.as_array(sun.NV_DATA_S(self.dky), (host.nx,))
        self.yv[:] = x0
        self.mem = sun.CVodeCreate(sun.CV_BDF, self.context)
        self.f_, self.g_ = sun.CVRhsFn(self._f), sun.CVRootFn(self._g)   # kept alive with self
        _ok(sun.CVodeInit(self.mem, self.f_, t0, self.y), "CVodeInit")
        if np.ndim(atol):      # one absolute tolerance a state: rtol times its nominal, as an importer sets it
            self.atol = sun.N_VNew_Serial(host.nx, self.context)
            np.ctypeslib.as_array(sun.NV_DATA_S(self.atol), (host.nx,))[:] = atol
            _ok(sundials_cvode.CVodeSVtolerances(self.mem, rtol, self.atol), "CVodeSVtolerances")
        else:
            _ok(sundials_cvode.CVodeSStolerances(self.mem, rtol, atol), "CVodeSStolerances")
        _ok(sun.CVodeRootInit(self.mem, host.nz, self.g_), "CVodeRootInit")
        self.matrix = sun.SUNDenseMatrix(host.nx, host.nx, self.context)
        self.solver = sun.SUNLinSol_Dense(self.y, self.matrix, self.context)
        _ok(sun.CVodeSetLinearSolver(self.mem, self.solver, self.matrix), "CVodeSetLinearSolver")
        _ok(sun.CVodeSetMaxNumSteps(self.mem, 1_000_000), "CVodeSetMaxNumSteps")
        _ok(sundials_cvode.CVodeSetStopTime(self.mem, end), "CVodeSetStopTime")
        sun.CVodeSetNoInactiveRootWarn(self.mem)
        self.end = end

    def _f(self, t, y, ydot, user_data):
        self.host._at(t, np.ctypeslib.as_array(sun.NV_DATA_S(y), (self.host.nx,)))
        self.host.calls.derivatives(sun.NV_DATA_S(ydot), self.host.nx)
        return 0

    def _g(self, t, y, gout, user_data):
        self.host._at(t, np.ctypeslib.as_array(sun.NV_DATA_S(y), (self.host.nx,)))
        self.host.fmu.getEventIndicators(gout, self.host.nz)
        return 0

    def step(self):
        """One internal step: (CVODE's flag, time reached: the root's far side at a root)."""
        t = sun.realtype(0.0)
        flag = sun.CVode(self.mem, self.end, self.y, byref(t), CV_ONE_STEP)
        _ok(min(flag, 0), "CVode")
        return flag, t.value

    def interpolate(self, t):
        _ok(sundials_cvode.CVodeGetDky(self.mem, float(t), 0, self.dky), f"CVodeGetDky at {t}")
        return self.dkyv.copy()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for name in ("CVodeGetNumSteps", "CVodeGetNumRhsEvals"):
            n = c_long(0)
            getattr(sundials_cvode, name)(self.mem, byref(n))
            self.host.counts[name] = self.host.counts.get(name, 0) + n.value
        sun.CVodeFree(byref(c_void_p(self.mem)))
        sundials_core.SUNLinSolFree(self.solver)
        sundials_core.SUNMatDestroy(self.matrix)
        sundials_core.N_VDestroy(self.y)
        sundials_core.N_VDestroy(self.dky)
        if hasattr(self, "atol"):
            sundials_core.N_VDestroy(self.atol)
        sundials_core.SUNContext_Free(byref(self.context))


def _ok(flag, what):
    if flag != 0:
        raise RuntimeError(f"{what} returned {flag}")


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
