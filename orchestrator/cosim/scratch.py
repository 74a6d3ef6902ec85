"""One temporary folder per process, always removed.

``watched_root()`` creates $TMPDIR/rdob-<pid>-*, where the FMUs' extraction
folders go (orchestrator.cosim.fmu); ``per_process_root()``, for ``rdob run``,
also makes it the process's temporary folder (``tempfile.tempdir``), so that
anything else temporary goes there too. It is removed at exit, after SIGINT/SIGTERM (which end
the run normally, orchestrator.cosim.interrupt), and after a SIGKILL too: a small
watchdog process, in its own session so that a terminal's Ctrl-C does not
reach it, waits for the end of a pipe that only this process holds and
removes the folder when the pipe closes, whatever ended the process.
"""
from __future__ import annotations

import atexit
import os
import shutil
import subprocess
import sys
import tempfile

_WATCH = ("import os, shutil, sys\n"
          "try:\n"
          "    while os.read(0, 65536):\n"
          "        pass\n"
          "except BaseException:\n"
          "    pass\n"
          "shutil.rmtree(sys.argv[1], ignore_errors=True)\n")
_root = None


def per_process_root() -> str:
    """The process's temporary folder (watched_root), made tempfile's default."""
    tempfile.tempdir = root = watched_root()
    return root


def watched_root() -> str:
    """The process's temporary folder, created and watched on first use."""
    global _root
    if _root is not None:
        return _root
    root = tempfile.mkdtemp(prefix=f"rdob-{os.getpid()}-")
    try:
        watchdog = subprocess.Popen([sys.executable, "-I", "-S", "-c", _WATCH, root], stdin=subprocess.PIPE,
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
    except OSError:
        watchdog = None                         # still removed at exit and on SIGINT/SIGTERM

    def remove() -> None:
        shutil.rmtree(root, ignore_errors=True)
        if watchdog is not None:
            watchdog.stdin.close()              # the watchdog finds nothing left and ends
    atexit.register(remove)
    _root = root
    return root
