"""Loads the rdob-cosim FMUs with fmpy, wires the paper's topologies and
steps them at 10 kHz. ``run`` is the notebook entry point: ``run("rdob1", stop_time=0.5)``, or
``run(Experiment(...))`` with the experiment built and checked first. Nothing here
imports pythonfmu: the analysis (orchestrator.report.stability,
orchestrator.report.linear_model) runs without it."""
from __future__ import annotations

import os
import sys
from typing import TYPE_CHECKING, Any

# The co-simulation is one thread, and a sweep runs one process per core: OpenBLAS's
# own threads only spin on the other core (one 333 x 333 solve of the harmonic fit took
# 150 ms instead of 1.7 ms on a busy 2-core machine). Set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# The rdob command (its console script, or python -m orchestrator.cli): a Ctrl-C while the
# command's modules import gives one line and exit 130, not a traceback from inside an import;
# cli.entry takes over once they are in.
if os.path.basename(sys.argv[0]) == "rdob" or sys.orig_argv[1:3] == ["-m", "orchestrator.cli"]:
    from .cosim.interrupt import while_starting
    while_starting()

if TYPE_CHECKING:
    from .experiment import Experiment, Kind, Master, Recording, ReferenceSignal, RunResult, run
    from .topologies import TOPOLOGIES

__all__ = ["run", "Experiment", "ReferenceSignal", "Master", "Kind", "Recording", "RunResult", "TOPOLOGIES"]


def __getattr__(name: str) -> Any:
    """The public names, each imported on its first use (PEP 562): `rdob --help` and the tools that
    need one submodule do not pay for numpy, fmpy and the masters."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module
    home = "topologies" if name == "TOPOLOGIES" else "experiment"
    value = getattr(import_module(f".{home}", __name__), name)
    globals()[name] = value              # the next look-up is a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
