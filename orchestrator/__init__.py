"""Loads the rdob-cosim FMUs with fmpy, wires the paper's topologies and
steps them at 10 kHz. ``run`` is the notebook entry point. Nothing here
imports pythonfmu: the analysis (orchestrator.report.stability,
orchestrator.linear_model) runs without it."""
from .run import RunResult, run
from .topologies import TOPOLOGIES

__all__ = ["run", "RunResult", "TOPOLOGIES"]
