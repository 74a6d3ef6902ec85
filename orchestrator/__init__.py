"""Loads the rdob-cosim FMUs with fmpy, wires the paper's topologies and
steps them at 10 kHz. ``run`` is the notebook entry point: ``run("rdob1", stop_time=0.5)``, or
``run(Experiment(...))`` with the experiment built and checked first. Nothing here
imports pythonfmu: the analysis (orchestrator.report.stability,
orchestrator.report.linear_model) runs without it."""
import os
import sys

# The co-simulation is one thread, and a sweep runs one process per core: OpenBLAS's
# own threads only spin on the other core (one 333 x 333 solve of the harmonic fit took
# 150 ms instead of 1.7 ms on a busy 2-core machine). Set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# The rdob command (its console script, or python -m orchestrator.cli): a Ctrl-C while the
# modules below import gives one line and exit 130, not a traceback from inside an import;
# cli.entry takes over once they are in.
if os.path.basename(sys.argv[0]) == "rdob" or sys.orig_argv[1:3] == ["-m", "orchestrator.cli"]:
    from .cosim.interrupt import while_starting
    while_starting()

from .experiment import Experiment, Kind, Master, Recording, ReferenceSignal, RunResult, run  # noqa: E402
from .topologies import TOPOLOGIES  # noqa: E402

__all__ = ["run", "Experiment", "ReferenceSignal", "Master", "Kind", "Recording", "RunResult", "TOPOLOGIES"]
