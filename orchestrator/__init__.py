"""Loads the rdob-cosim FMUs with fmpy, wires the paper's topologies and
steps them at 10 kHz. ``run`` is the notebook entry point."""
from .run import RunResult, run
from .topologies import TOPOLOGIES

__all__ = ["run", "RunResult", "TOPOLOGIES"]
