"""The harmonic fit's compiled arithmetic (fit_kernel.c): loaded on first use, None without a C compiler.

Compiled like the step executor (orchestrator.cosim.executor: its flags, -ffp-contract=off among them, and
its cache folder), into <cache>/fit_kernel-<digest of the source and flags>.so. Without it
results.harmonic_fit runs the same arithmetic in numpy, to the same bits.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from components.packaging.files import write_atomically

SOURCE = Path(__file__).resolve().parent / "fit_kernel.c"
_LOADED = []


def _compiled() -> Path | None:
    from ..cosim.executor import CFLAGS, cache_dir
    digest = hashlib.sha256(SOURCE.read_bytes() + " ".join(CFLAGS).encode()).hexdigest()[:16]
    target = cache_dir() / f"fit_kernel-{digest}.so"
    if target.exists():
        return target
    cc = shutil.which(os.environ.get("CC", "cc"))
    if sys.platform != "linux" or cc is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        built = Path(tmp) / target.name
        try:
            done = subprocess.run([cc, *CFLAGS, str(SOURCE), "-o", str(built)], capture_output=True, text=True)
        except OSError:
            return None
        if done.returncode != 0:
            return None
        data = built.read_bytes()
    try:
        write_atomically(target, data)           # atomic: a sweep's workers may compile at once
    except OSError:                              # an unwritable cache: a private copy
        target = Path(tempfile.mkdtemp(prefix="rdob-fit-")) / target.name
        target.write_bytes(data)
    return target


def library() -> ctypes.CDLL | None:
    """fit_kernel.c loaded (its three functions typed), or None where it cannot be built."""
    if not _LOADED:
        path = _compiled()
        lib = None
        if path is not None:
            lib = ctypes.CDLL(str(path))
            p, n = ctypes.c_void_p, ctypes.c_ssize_t
            lib.rdob_block_sums.argtypes = (p, n, p, p, n, n, p, p)
            lib.rdob_block_sums.restype = None
            lib.rdob_substitute.argtypes = (p, p, p, p, n, p, p, p)
            lib.rdob_substitute.restype = None
            lib.rdob_removed.argtypes = (p, p, p, n, ctypes.c_double, p)
            lib.rdob_removed.restype = ctypes.c_double
        _LOADED.append(lib)
    return _LOADED[0]
