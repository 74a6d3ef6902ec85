"""The harmonic fit's compiled arithmetic (fit_kernel.c): loaded on first use, None without a C compiler.

Compiled like the step executor (orchestrator.cosim.executor.compile_library: its flags, -ffp-contract=off
among them, and its cache folder). Without it results.harmonic_fit runs the same arithmetic in numpy, to
the same bits.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

SOURCE = Path(__file__).resolve().parent / "fit_kernel.c"
_LOADED = []


def library() -> ctypes.CDLL | None:
    """fit_kernel.c loaded (its three functions typed), or None where it cannot be built."""
    if not _LOADED:
        from ..cosim.executor import compile_library
        path = compile_library("fit_kernel", (SOURCE,))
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
