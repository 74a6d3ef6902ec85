"""The master algorithm: fixed-step co-simulation of a topology at Ts.

Gauss-Seidel (default): at each communication point the outputs that
depend on no input (ModelStructure) are read first; then the instances are
visited in an order derived from the declared output -> input dependencies,
each getting the inputs its dependent outputs need before those outputs
are read; then the remaining inputs are set and every instance steps.
The co-simulation then equals the monolithic discrete-time loop. Jacobi (``mode="jacobi"``): read every output, set
every input, step every instance, as libcosim- and ecos-style masters do,
after propagating the initial values as they do (orchestrator.cosim.initial_values);
each feedthrough link then lags one step.

Sum blocks are computed by the master as junctions unless ``junctions`` is
False (then they run as Sum FMUs). The step is a plan (orchestrator.cosim.plan),
executed by the compiled loop of orchestrator.cosim.executor when a C compiler is
there, else by ``CoSimulation._loop`` (fmpy's raw ctypes functions with
preallocated argument arrays: no per-step allocation); both give the same bits.
"""
from __future__ import annotations

import ctypes
import time as clock
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from components.model.sources import Sum

from .executor import choose as choose_executor, run_c
from .fmu import Instance, description
from .initial_values import propagate
from ..observer.outcome import RUNAWAY_BOUND_V
from .plan import Diverged, DoStep, Exchange, Junction, Record, RowSink, Runaway, StepPlan, do_steps, execute

if TYPE_CHECKING:
    from pathlib import Path

    import numpy as np

    from ..topologies import Overrides, Topology


class AlgebraicLoop(Exception):
    """A cycle of direct feedthrough; the message names it."""


class _Node:
    """One block in the loop: an FMU instance or a junction (sum)."""

    def __init__(self, name, block):
        self.name, self.block = name, block
        self.inputs = {}          # input variable -> signal slot
        self.outputs = {}         # output variable -> signal slot
        self.dependent = set()    # outputs that depend on some input
        self.feedthrough = set()  # inputs some dependent output needs


class CoSimulation:
    """A topology instantiated from FMU files, ready to ``run``; its instances are those a closed
    master on the same FMUs released, reset, where there are (Instance.acquire)."""

    instance_class = Instance       # orchestrator.cosim.me_master.MeSimulation: the Model Exchange instances

    def __init__(self, topology: Topology, fmu_paths: Mapping[str, str | Path], mode: str = "gauss-seidel",
                 junctions: bool = True, overrides: Overrides | None = None, logging: bool = False) -> None:
        if mode not in ("gauss-seidel", "jacobi"):
            raise ValueError(f"master mode '{mode}' is not 'gauss-seidel' or 'jacobi'")
        self.topology, self.mode = topology, mode
        overrides = overrides or {}
        unknown = set(overrides) - set(topology.blocks)
        if unknown:
            raise ValueError(f"no instance {', '.join(sorted(unknown))} in topology "
                             f"'{topology.name}' (has: {', '.join(topology.blocks)})")
        self.nodes, self.instances = {}, {}
        self._junction_model = None                       # Sum's description: the junctions' units
        try:
            for name, block in topology.blocks.items():
                node = self.nodes[name] = _Node(name, block)
                params = {**block.parameters, **overrides.get(name, {})}
                if junctions and block.model == "Sum":     # the Sum core checks the signs
                    node.signs = Sum([params.get(f"sign{i}", d)
                                      for i, d in enumerate(Sum.DEFAULT_SIGNS, 1)]).signs
                    if self._junction_model is None:
                        self._junction_model = description(fmu_paths["Sum"])
                    continue
                self.instances[name] = self.instance_class.acquire(fmu_paths[block.model], name, params,
                                                                   logging=logging)
            self._wire()
            self.order = self._order()
        except BaseException:
            self.close()
            raise

    # --- structure ---------------------------------------------------------
    def _wire(self):
        self.slots = {}                                   # "inst.var" -> index in the signal list
        for src, dst in self.topology.connections:
            for port in (src, dst):
                name, var = port.split(".", 1)
                if name not in self.nodes:
                    raise ValueError(f"connection {src} -> {dst}: no instance '{name}'")
            slot = self.slots.setdefault(src, len(self.slots))
            name, var = src.split(".", 1)
            self.nodes[name].outputs[var] = slot
            name, var = dst.split(".", 1)
            self.nodes[name].inputs[var] = slot
        source = {dst: src for src, dst in self.topology.connections}
        self.columns = {}                                 # recorded column -> slot
        for column, port in self.topology.signals.items():
            port = source.get(port, port)                 # an input records what feeds it
            if port and port not in self.slots:
                name, var = port.split(".", 1)
                self.slots[port] = len(self.slots)
                self.nodes[name].outputs[var] = self.slots[port]
            if port:
                self.columns[column] = port
        self.units = {port: self._unit(port) for port in self.slots}
        for name, node in self.nodes.items():
            inst = self.instances.get(name)
            if inst is None:                              # junction: y depends on every input
                node.dependent, node.feedthrough = set(node.outputs), set(node.inputs)
                continue
            for var in list(node.inputs) + list(node.outputs):
                inst.vr(var)                              # unknown names fail here, by name
            deps = {u.variable.name: {d.name for d in u.dependencies} if u.dependencies is not None
                    else set(node.inputs) for u in inst.description.outputs}
            # a Model Exchange FMU lists its states among an output's dependencies (FMI 2.0.4
            # section 3.2.2); only inputs make an output direct feedthrough
            node.dependent = {v for v in node.outputs if deps.get(v, set()) & set(node.inputs)}
            node.feedthrough = set().union(*(deps[v] for v in node.dependent)) & set(node.inputs)

    def _unit(self, port):
        """The unit an FMU declares for ``port`` ("inst.var"); junctions are Sum's ``y``."""
        name, var = port.split(".", 1)
        inst = self.instances.get(name)
        variables = inst.variables if inst is not None else \
            {v.name: v for v in self._junction_model.modelVariables}
        variable = variables.get(var)
        return getattr(variable, "unit", None)

    def _order(self):
        """Topological order over feedthrough edges; a cycle is an AlgebraicLoop."""
        producer = {n.outputs[v]: name for name, n in self.nodes.items() for v in n.dependent}
        after = {name: {producer[n.inputs[v]] for v in n.feedthrough if n.inputs[v] in producer}
                 for name, n in self.nodes.items()}
        order, state = [], {}

        def visit(name: str, path: list[str]) -> None:
            if state.get(name) == "done":
                return
            if state.get(name) == "active":
                cycle = path[path.index(name):] + [name]
                raise AlgebraicLoop("algebraic loop (direct feedthrough cycle): " + " -> ".join(cycle))
            state[name] = "active"
            for dep in sorted(after[name]):
                visit(dep, path + [name])
            state[name] = "done"
            order.append(name)
        for name in self.nodes:
            visit(name, [])
        return order

    # --- the step plan ----------------------------------------------------------
    def _exchanges(self):
        """Per instance, its prepared FMI calls (plan.Exchange) and its DoStep."""
        prepared = {}
        for name, inst in self.instances.items():
            node = self.nodes[name]
            # Fresh function objects without fmpy's argtypes: with preconverted
            # arguments a call costs half (fmpy's argument conversion is ~1 us).
            raw = {f: _raw_function(inst.fmu.dll, f) for f in
                   ("fmi2SetReal", "fmi2GetReal", "fmi2GetInteger", "fmi2DoStep")}
            comp = ctypes.c_void_p(inst.fmu.component)

            def call(function: str, pairs: list[tuple[str, int]], ctype: type) -> Exchange:
                vrs = (ctypes.c_uint * len(pairs))(*[inst.vr(v) for v, _ in pairs])
                return Exchange(raw[function], comp, vrs, ctypes.c_size_t(len(pairs)), (ctype * len(pairs))(),
                                tuple(enumerate(s for _, s in pairs)), function == "fmi2SetReal", inst)

            def outs(dependent: bool) -> list[Exchange]:
                pairs = [(v, s) for v, s in node.outputs.items() if (v in node.dependent) == dependent]
                real = [(v, s) for v, s in pairs if inst.variables[v].type == "Real"]
                other = [(v, s) for v, s in pairs if inst.variables[v].type != "Real"]
                return [c for c in (call("fmi2GetReal", real, ctypes.c_double),
                                    call("fmi2GetInteger", other, ctypes.c_int)) if c.count.value]
            ins = sorted(node.inputs.items())

            def sets(pairs: list[tuple[str, int]]) -> list[Exchange]:
                return [call("fmi2SetReal", pairs, ctypes.c_double)] if pairs else []
            prepared[name] = {"free": outs(False), "bound": outs(True),
                              "early": sets([(v, s) for v, s in ins if v in node.feedthrough]),
                              "late": sets([(v, s) for v, s in ins if v not in node.feedthrough]),
                              "all_in": sets(ins), "step": DoStep(raw["fmi2DoStep"], comp, name)}
        return prepared

    def _junction(self, name, held):
        node = self.nodes[name]
        terms = tuple((node.signs[i - 1], slot) for i in range(1, 5)
                      if (slot := node.inputs.get(f"u{i}")) is not None and node.signs[i - 1])
        return Junction(terms, tuple(node.outputs.values()), [0.0] * len(self.slots), held)

    def plan(self) -> StepPlan:
        """The StepPlan of this master mode (instances must be instantiated)."""
        p = self._exchanges()
        free = [c for x in p.values() for c in x["free"]]
        if self.mode == "gauss-seidel":
            ordered = [self._junction(name, held=False) if name not in p else
                       p[name]["early"] + p[name]["bound"] for name in self.order]
            late = [c for x in p.values() for c in x["late"]]
        else:                 # Jacobi: every output first, a junction sees last step's inputs
            free += [c for x in p.values() for c in x["bound"]]
            ordered = [self._junction(name, held=True) for name in self.order if name not in p]
            late = [c for x in p.values() for c in x["all_in"]]
        return StepPlan(free, ordered, late, [x["step"] for x in p.values()])

    def _kept_plan(self) -> StepPlan:
        """``plan()``, or the plan an earlier Gauss-Seidel master made of the same instances (acquired again:
        orchestrator.cosim.fmu) wired alike: a sweep's next point on the same FMUs. A plan is structure only
        (prepared calls into the instances, slots, order); the values it exchanges are set at every step before
        they are read, so a kept plan gives a new one's bits (tests/test_sweep_reuse.py). Jacobi plans hold
        their junctions' inputs: always new."""
        if self.mode != "gauss-seidel":
            return self.plan()
        key = (self.mode, len(self.slots), tuple(self.order),
               tuple((name, tuple(node.inputs.items()), tuple(node.outputs.items()), tuple(sorted(node.dependent)),
                      tuple(sorted(node.feedthrough)), tuple(getattr(node, "signs", ())),
                      self.instances[name].serial if name in self.instances else None)
                     for name, node in self.nodes.items()))
        plan = _PLANS.pop(key, None)
        if plan is None:
            plan = self.plan()
            while len(_PLANS) >= PLANS_KEPT:
                del _PLANS[next(iter(_PLANS))]
        _PLANS[key] = plan                        # the newest last
        return plan

    # --- run -----------------------------------------------------------------
    def run(self, stop_time: float, step: float = 1e-4, bound: float = RUNAWAY_BOUND_V,
            progress: Callable[[int, int], object] | None = None, record: RowSink | None = None,
            executor: str = "auto") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Simulate [0, stop_time]; returns (columns, status dict).
        ``record`` is the sink of the rows (default: a plan.Record in memory;
        orchestrator.observer.sink.Stream streams them to a file).

        Stops early, keeping what it has, when a signal is non-finite or a
        signal declared in volts leaves +-bound [V] (status 'diverged' with
        the time and the signal); counters and other units are never
        compared with the bound. Any other run goes to its end ('ok'; the
        caller labels it further, orchestrator.observer.outcome). ``executor``: 'c'
        (the compiled loop, orchestrator.cosim.executor), 'python' (``_loop``) or
        'auto' (C when a C compiler is there); both give the same bits, and
        the status says which ran.
        """
        which = choose_executor(executor)
        n = int(round(stop_time / step)) + 1
        for inst in self.instances.values():
            inst.initialize(0.0)
        record = Record(n, len(self.slots)) if record is None else record
        plan = self._kept_plan()
        if self.mode == "jacobi":                 # as libcosim and ecos do before their first step
            propagate(plan, len(self.slots), len(self.nodes) + 1)
        runaway = Runaway(self.slots, self.units, bound)
        status = {"status": "ok"}
        start = clock.perf_counter()
        try:
            if which == "c":
                run_c(plan, len(self.slots), record, runaway, n, step, progress, self.instances)
            else:
                self._loop(plan, record, runaway, n, step, progress)
        except Diverged as d:
            status = {"status": "diverged", "time": d.t, "signal": d.signal, "value": d.value}
        wall = clock.perf_counter() - start
        status.update(wall_time=wall, steps=record.count, bound=bound, executor=which)
        return record.columns(self.slots, step), status

    def _loop(self, plan, record, runaway, n, step, progress):
        """The Python executor of ``plan``: n communication points into ``record``
        (``_communicate`` at each, ``_advance`` between; Model Exchange overrides both)."""
        sig = [0.0] * len(self.slots)
        buf, i = record.buffer(), 0
        communicate, advance = self._communicate, self._advance     # bound once, not per step
        try:
            for k in range(n):
                t = k * step
                communicate(plan, sig, t)
                buf[i] = sig
                i += 1
                runaway.check(t, sig)
                if i == len(buf):
                    record.commit(i)
                    buf, i = record.buffer(), 0
                if k + 1 < n:
                    advance(plan, t, step)
                if progress is not None and k % 1000 == 0:
                    progress(k, n)
        finally:
            record.commit(i)

    def _communicate(self, plan, sig, t):
        """The signals at communication point t into ``sig`` (inputs set, outputs read)."""
        execute(plan, sig)

    def _advance(self, plan, t, step):
        """From t to t + step: every instance's doStep."""
        failed = do_steps(plan.steps, t, step)
        if failed:
            raise self.instances[failed].failure("fmi2DoStep failed")

    def close(self) -> None:
        """Release the instances for the next master on the same FMUs (orchestrator.cosim.fmu: reset and reused)."""
        for inst in self.instances.values():
            inst.release()
        self.instances = {}


_PLANS: dict[tuple, StepPlan] = {}
"""The plans of the last few Gauss-Seidel masters, by their wiring and their instances' serials (never reused)."""
PLANS_KEPT = 8


def _raw_function(dll, name):
    function = dll[name]                 # indexing gives a new object: fmpy's stays as it is
    function.restype = ctypes.c_int
    return function
