"""Initial-value propagation of the Jacobi master, as libcosim and ecos do it.

Before their first step both engines read every output and set every
input, repeatedly (once per instance), so that at t = 0 every input already
holds the consistent value of its source (orchestrator/export/engines.py describes
their source). ``propagate`` does the same with a master's ``StepPlan`` in
mode 'jacobi': read every output, evaluate the junctions (instantaneously,
as a Sum FMU's output follows its inputs), set every input, until nothing
changes. The held junctions then start from the consistent inputs, so the
first Jacobi step sees what the engines' first step sees. Gauss-Seidel needs
none of this: its first communication point is consistent by construction.
"""
from __future__ import annotations

from .plan import Junction, StepPlan, exchange


def propagate(plan: StepPlan, width: int, rounds: int) -> int:
    """Set every input of a Jacobi ``plan`` to the fixed point of output -> input
    transfers at the current time, in at most ``rounds`` passes; returns the passes made."""
    sig = [0.0] * width
    junctions = [stage for stage in plan.ordered if type(stage) is Junction]
    passes = 0
    for passes in range(1, rounds + 1):
        before = list(sig)
        exchange(plan.free, sig)                 # in mode 'jacobi': every output
        for j in junctions:
            total = 0.0
            for sign, slot in j.terms:
                total += sign * sig[slot]
            for slot in j.outputs:
                sig[slot] = total
        exchange(plan.late, sig)                 # in mode 'jacobi': every input
        if sig == before:
            break
    for j in junctions:                          # the first step's junction inputs
        for _, slot in j.terms:
            j.last[slot] = sig[slot]
    return passes
