"""Parameter checks shared by every numeric core.

Each check raises ``ValueError`` naming the parameter, its value and the
allowed range, so the same sentence reaches a Python user and an FMI log.
"""
from __future__ import annotations

import math


def finite(name: str, value: object) -> float:
    """Return ``value`` as float; refuse NaN/Inf and non-numbers."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value} is not finite")
    return value


def positive(name: str, value: object) -> float:
    """A finite value > 0."""
    value = finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} = {value:g} must be > 0")
    return value


def non_negative(name: str, value: object) -> float:
    """A finite value >= 0."""
    value = finite(name, value)
    if value < 0.0:
        raise ValueError(f"{name} = {value:g} must be >= 0")
    return value


def in_range(name: str, value: object, low: float, high: float) -> float:
    """A finite value with low <= value <= high."""
    value = finite(name, value)
    if not low <= value <= high:
        raise ValueError(f"{name} = {value:g} must be in [{low:g}, {high:g}]")
    return value


def greater(name: str, value: object, other_name: str, other: float) -> float:
    """A finite value strictly greater than another parameter."""
    value = finite(name, value)
    if value <= other:
        raise ValueError(f"{name} = {value:g} must be > {other_name} = {other:g}")
    return value


def snapped_step(dt: float) -> float:
    """dt [s] rounded to 12 significant digits, for a continuous block's propagator.

    A master that keeps time on its own grid hands over steps that differ
    from the nominal one in the last bits (libcosim's h = t_{k+1} - t_k on
    its nanosecond clock is 1e-4 s +- 1 ulp); those steps share one
    propagator, so the result does not depend on the master's time
    arithmetic. Plain arithmetic (no libm) in an order
    components/native/numerics/checks.c repeats bit for bit: scale by an exact power
    of ten into [1e11, 1e12), round half to even, divide back. Steps outside
    [1e-10, 1e11) s are returned as they are.
    """
    if not 1e-10 <= dt < 1e11:
        return dt
    scale = 1.0
    while dt * scale < 1e11:      # at most 21 times: every power of ten up to 1e22 is exact
        scale *= 10.0
    return round(dt * scale) / scale


def step_count(step_size: float, Ts: float, rel_tol: float = 1e-9) -> int:
    """Number of whole steps of ``Ts`` in ``step_size``, or ValueError.

    The orchestrator's grid: a master step that is a whole number of the
    blocks' Ts, a stop time that is a whole number of master steps. (The
    FMUs themselves count samples with ``sample_instants``.)
    """
    step_size = finite("step size", step_size)
    n = round(step_size / Ts)
    if n < 1 or abs(step_size - n * Ts) > rel_tol * step_size:
        raise ValueError(
            f"step size {step_size:g} s is not a positive integer multiple of Ts = {Ts:g} s")
    return n


SAMPLE_TOL = 1e-9
"""[samples] A step that ends within this of a sample instant ends on it."""


def sample_instants(frac: float, h: float, Ts: float) -> tuple[int, float]:
    """(n, frac_end): the sample instants a communication step of h [s] reaches.

    A discrete block is at sample instant k plus ``frac`` samples (0 <= frac < 1,
    0 at the instant itself). The step ends x = frac + h/Ts samples after instant
    k; it reaches the instants k+1 .. k+n, n = floor(x + SAMPLE_TOL), the count of
    instants at or before its end within SAMPLE_TOL samples, and ends frac_end =
    x - n samples after instant k+n, 0 when that is within SAMPLE_TOL (the step
    ends on the instant). Counting from the block's own position, not from the
    master's clock, makes h = Ts, 2 Ts, 10 Ts land on instants whatever time
    arithmetic the master does: n is round(h/Ts) and frac_end is 0, as ever.
    x - n is exact (Sterbenz), so frac_end is in (SAMPLE_TOL, 1 - SAMPLE_TOL) when
    not 0. The same operations as sample_instants in components/native/front/machine.c.
    """
    x = frac + h / Ts
    n = math.floor(x + SAMPLE_TOL)
    rest = x - n
    return n, (rest if rest > SAMPLE_TOL else 0.0)
