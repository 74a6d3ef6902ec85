"""Polynomial products in plain floats, in one fixed order of operations.

numpy.polymul is numpy.convolve, which sums its products with the BLAS dot
kernel: the order of those sums, and so the last bits of every coefficient,
depend on which OpenBLAS kernel the machine picks (Haswell, SkylakeX, ...).
Every coefficient an FMU gets is multiplied out here instead, so it has the
same bits on every machine; components/native/models/piezo_plant.c builds P_n's
polynomials with the same sums.
"""
from __future__ import annotations

from functools import reduce
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Iterable


def mul(p: Iterable[float], q: Iterable[float]) -> list[float]:
    """p * q, coefficient lists in descending powers: c[k] = sum_i p[i] q[k - i],
    summed over i ascending (the order numpy.convolve's result rounds to within an ulp)."""
    p = [float(v) for v in p]
    q = [float(v) for v in q]
    if not p or not q:
        return []
    out = []
    for k in range(len(p) + len(q) - 1):
        acc = None
        for i in range(max(0, k - len(q) + 1), min(k, len(p) - 1) + 1):
            term = p[i] * q[k - i]
            acc = term if acc is None else acc + term
        out.append(acc)
    return out


def product(factors: Iterable[Iterable[float]], gain: float = 1.0) -> list[float]:
    """gain * the product of ``factors`` (each a coefficient list), multiplied left to right."""
    return [gain * v for v in reduce(mul, factors, [1.0])]
