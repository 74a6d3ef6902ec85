"""A topology evaluated on the numeric cores alone: no FMI, no master.

The reference the co-simulation is tested against, derived from the same
description (orchestrator.topologies) instead of being written out per loop.
At every sample k each port's value is computed when first needed: an output
that depends on inputs (the core's ``feedthrough``) first gets the values of
the ports that feed those inputs, recursively; then every core commits sample
k with all its inputs and holds them over the step. This is the discrete-time
loop the Gauss-Seidel master must reproduce, computed a different way (by
demand, from the cores' own feedthrough, not from FMU model descriptions).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from components.model import cores

if TYPE_CHECKING:
    from orchestrator.topologies import Topology


def simulate(topology: Topology, n: int, overrides: Mapping[str, Mapping[str, Any]] | None = None,
             step: float | None = None) -> dict[str, np.ndarray]:
    """{port: array} of every connected output and recorded signal over n samples,
    plus 'time' [s]; ``overrides`` = {instance: {parameter: value}}; ``step`` [s], default
    the first discrete block's Ts."""
    overrides = overrides or {}
    blocks = {name: cores.make(b.model, {**b.parameters, **overrides.get(name, {})}, name)
              for name, b in topology.blocks.items()}
    step = step or next((c.Ts for c in blocks.values() if c.Ts is not None), None)
    source = {dst: src for src, dst in topology.connections}
    ports = list(dict.fromkeys([src for src, _ in topology.connections]
                               + [source.get(p, p) for p in topology.signals.values() if p]))
    record = {port: np.empty(n) for port in ports}

    for k in range(n):
        values = {}

        def value(port, path=()):
            if port not in values:
                name, var = port.split(".", 1)
                if port in path:
                    raise ValueError(f"algebraic loop through {port}")
                core = blocks[name]
                needed = {u: value(source[f"{name}.{u}"], path + (port,)) for u in core.feedthrough.get(var, ())
                          if f"{name}.{u}" in source}
                values[port] = float(core.output(var, needed))
            return values[port]
        for port in ports:
            record[port][k] = value(port)
        if k + 1 < n:
            for name, core in blocks.items():
                inputs = {u: value(source[f"{name}.{u}"]) for u in core.inputs if f"{name}.{u}" in source}
                core.advance(inputs, step)
    record["time"] = np.arange(n) * step
    return record
