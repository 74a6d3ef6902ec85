"""Lifecycles of FMUs through fmpy, each ending on the normal exit path (Py_Finalize, atexit,
every library's destructors), where pythonfmu 0.7.0's heap corruption showed.

    python lifecycles.py PATHS_JSON JOBS PARALLEL
        JOBS lifecycles in children forked from this process, PARALLEL at a time, alternately
        with and without NaN/Inf refusals; scipy (the FMUs' import) is loaded before forking.
        Prints [[refused, wait status], ...] as JSON.
    python lifecycles.py PATHS_JSON --fresh refuse|plain
        one lifecycle in this process, scipy imported only by the FMUs (after pythonfmu's
        runtime: the order in which the corruption shows).

Used by tests/test_heap_at_exit.py (forked) and benchmarks/heap_at_exit.py (fresh).
"""
import json
import math
import os
import sys

FRESH = sys.argv[2] == "--fresh"
if not FRESH:
    import scipy.linalg  # noqa: F401  loaded once before forking
    import scipy.signal  # noqa: F401

from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi1 import FMICallException  # noqa: E402
from fmpy.fmi2 import FMU2Slave, fmi2Error  # noqa: E402

FMUS = [(extract(p), read_model_description(p)) for p in json.loads(sys.argv[1])]


def lifecycle(refuse):
    """Load every FMU, (refuse NaN and Inf inputs,) step 10 times, free them all."""
    loaded = []
    for folder, md in FMUS:
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, instanceName=md.modelName.lower(),
                        modelIdentifier=md.coSimulation.modelIdentifier)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        u = [v.valueReference for v in md.modelVariables if v.name == "u"]
        if refuse:
            for bad in (math.nan, math.inf):
                try:
                    fmu.setReal(u, [bad])
                except FMICallException as refusal:
                    if refusal.status != fmi2Error:
                        raise
                else:
                    raise SystemExit(f"{md.modelName}: u = {bad} was accepted")
        for k in range(10):
            fmu.setReal(u, [0.1])
            fmu.doStep(k * 1e-4, 1e-4)
        loaded.append(fmu)
    for fmu in loaded:
        fmu.terminate()
        fmu.freeInstance()


if FRESH:
    lifecycle(sys.argv[3] == "refuse")
    sys.exit(0)

jobs = [i % 2 == 0 for i in range(int(sys.argv[2]))]
parallel = int(sys.argv[3])
running, outcomes = {}, []
while jobs or running:
    while jobs and len(running) < parallel:
        refuse = jobs.pop()
        pid = os.fork()
        if pid == 0:
            lifecycle(refuse)
            sys.exit(0)                 # the normal exit path, in the child
        running[pid] = refuse
    pid, status = os.wait()
    outcomes.append([running.pop(pid), status])
print(json.dumps(outcomes))
