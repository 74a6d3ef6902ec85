"""Processes that load our FMUs through fmpy, step, free them and exit never abort.

The cause found (issue 12): pythonfmu 0.7.0's runtime keeps its interpreter
state in a static std::shared_ptr, and resets it again from a destructor
that glibc's _dl_fini runs after the C++ static destructors have destroyed
it: a reference count decremented in freed memory, which corrupted the heap
("corrupted double-linked list" in libgfortran's fini) in about 1 exit in
60 under load. The pythonfmu front (components/native/fmi2_shim.c) resets it
itself while it is alive, when it is unloaded and from an atexit handler,
so both later resets find it empty.

Each child is forked from a driver that has imported fmpy, numpy and scipy
(the FMUs' own imports), so that 400 lifecycles fit in CI time; from the
fork on it loads both kinds of PiezoPlant, HinfController and CgLp,
(optionally) has NaN and Inf inputs refused by every one, steps, frees
them and leaves through the normal exit path (Py_Finalize, atexit, every
library's destructors), where the corruption showed.

This test guards the lifecycle and the exit path; it does not reproduce the
corruption itself: on FMUs built without the front's reset, 400 forked
children exited cleanly too. Fresh processes that import scipy only through
the FMUs do reproduce it (7 of 120 aborted, "corrupted double-linked list"),
and benchmarks/heap_at_exit.py runs that check: ~1 s of CPU a process, too
slow for CI at 400.
"""
import json
import subprocess
import sys

import pytest

DRIVER = r"""
import json, math, os, sys
import numpy, scipy.linalg, scipy.signal            # the FMUs' imports, loaded once before forking
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2Error

fmus = [(p, extract(p), read_model_description(p)) for p in json.loads(sys.argv[1])]
jobs = [i % 2 == 0 for i in range(int(sys.argv[2]))]     # alternately with and without refusals
parallel = int(sys.argv[3])


def lifecycle(refuse):
    loaded = []
    for path, folder, md in fmus:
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

running, outcomes = {}, []
while jobs or running:
    while jobs and len(running) < parallel:
        refuse = jobs.pop()
        pid = os.fork()
        if pid == 0:
            lifecycle(refuse)
            sys.exit(0)                 # the normal exit path: Py_Finalize, atexit, destructors
        running[pid] = refuse
    pid, status = os.wait()
    outcomes.append([running.pop(pid), status])
print(json.dumps(outcomes))
"""


@pytest.mark.slow
def test_400_lifecycles_under_load_never_abort(fmus, native_fmus):
    """200 processes with refusals and 200 without, 8 at a time beside two busy loops."""
    paths = [str(kinds[m]) for kinds in (fmus, native_fmus) for m in ("PiezoPlant", "HinfController", "CgLp")]
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        proc = subprocess.run([sys.executable, "-c", DRIVER, json.dumps(paths), "400", "8"],
                              capture_output=True, text=True, timeout=1200)
    finally:
        for p in busy:
            p.kill()
            p.wait()
    assert proc.returncode == 0, proc.stderr[-3000:]
    outcomes = json.loads(proc.stdout.splitlines()[-1])
    failed = [(refuse, status) for refuse, status in outcomes if status != 0]
    print(f"\n{len(outcomes)} lifecycles ({sum(r for r, _ in outcomes)} with NaN/Inf refusals): "
          f"{len(failed)} ended abnormally {failed[:10]}")
    assert len(outcomes) == 400
    assert failed == [], (failed, proc.stderr[-3000:])
