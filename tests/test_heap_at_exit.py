"""Processes that load our FMUs through fmpy, step, free them and exit never abort.

The cause: pythonfmu 0.7.0's runtime keeps its interpreter
state in a static std::shared_ptr, and resets it again from a destructor
that glibc's _dl_fini runs after the C++ static destructors have destroyed
it: a reference count decremented in freed memory, which corrupted the heap
("corrupted double-linked list" in libgfortran's fini) in about 1 exit in
60 under load. The pythonfmu front (components/fmi/fmi2_shim.c) resets it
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
from pathlib import Path

import pytest

DRIVER = Path(__file__).parent / "hosts" / "lifecycles.py"


@pytest.mark.slow
def test_400_lifecycles_under_load_never_abort(fmus, native_fmus):
    """200 processes with refusals and 200 without, 8 at a time beside two busy loops."""
    paths = [str(kinds[m]) for kinds in (fmus, native_fmus) for m in ("PiezoPlant", "HinfController", "CgLp")]
    # at the lowest priority: they fill every moment the cores would idle, and leave the other tests' CPU alone
    busy = [subprocess.Popen([sys.executable, "-c", "import os; os.nice(19)\nwhile True: pass"]) for _ in range(2)]
    try:
        proc = subprocess.run([sys.executable, str(DRIVER), json.dumps(paths), "400", "8"],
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
