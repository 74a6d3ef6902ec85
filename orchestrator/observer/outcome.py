"""What a run did: its status (ok, too-short, saturated, growing, diverged)
and the metrics every status reports, from the recorded signals.

A status is a result, not an error: the master stops a run only when a
signal is non-finite or a voltage leaves the runaway bound (``diverged``);
every other run goes to its end and is labelled here by what happened.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np

from components.model.paper import TS

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

RUNAWAY_BOUND_V = 1e9
"""Runaway bound [V] on every signal whose FMU declares it in volts. It only catches a
numerical runaway: RDOB-2 as published winds its DOB up to a bounded plateau of
|u_p| ~ 5e6 V (the amplifier clipping at 350 V), which a 1e6 V bound would call diverged."""
SETTLE_S = 0.1
"""Start-up transient [s] left out of the metrics and the status windows."""
SATURATED_FRACTION = 0.01
"""Fraction of samples after settling with |u_p| > u_max from which a run is 'saturated'."""
GROWTH_WINDOW = 0.1
"""Length of both growth windows, as a fraction of the run."""
GROWTH_FACTOR = 10.0
"""RMS e of the last window over that of the first window after settling, beyond which a run is 'growing'."""

STATUSES = ("ok", "too-short", "saturated", "growing", "diverged")
CRITERIA = {
    "ok": f"finite, every voltage within +-bound, clip fraction < {SATURATED_FRACTION:g} after {SETTLE_S:g} s",
    "too-short": f"the run ends before its metric window: less than one period of the reference (or "
                 f"fewer than 2 samples) after the {SETTLE_S:g} s settling time; its error metrics are null",
    "saturated": f"clip fraction (samples with |u_p| > u_max after {SETTLE_S:g} s) >= {SATURATED_FRACTION:g}",
    "growing": f"RMS e over the last {GROWTH_WINDOW:.0%} of the run > {GROWTH_FACTOR:g} x RMS e over the "
               f"{GROWTH_WINDOW:.0%} of the run after {SETTLE_S:g} s (evaluated when the windows do not overlap)",
    "diverged": "a non-finite signal, or a voltage beyond +-bound: the run stops there (time and signal recorded)",
}
"""The criterion of each status, as written into every run's JSON."""


def clip_fraction(time: ArrayLike, u_p: ArrayLike, u_max: float) -> float:
    """Fraction of the samples after settling at which the amplifier clips (|u_p| > u_max);
    the whole run when it is shorter than the settling time."""
    u_p = np.asarray(u_p)
    window = np.asarray(time) >= SETTLE_S
    if not window.any():
        window = np.ones_like(window)
    return float(np.mean(np.abs(u_p[window]) > u_max)) if u_p.size else 0.0


def growth_ratio(time: ArrayLike, e: ArrayLike) -> float | None:
    """RMS e over the last GROWTH_WINDOW of the run / RMS e over the GROWTH_WINDOW after
    settling; None when the two windows overlap (run too short)."""
    time, e = np.asarray(time), np.asarray(e)
    if time.size < 2:
        return None
    span = GROWTH_WINDOW * time[-1]
    first = (time >= SETTLE_S) & (time < SETTLE_S + span)
    last = time > time[-1] - span
    if not first.any() or not last.any() or SETTLE_S + span > time[-1] - span:
        return None
    rms_first = float(np.sqrt(np.mean(e[first] ** 2)))
    rms_last = float(np.sqrt(np.mean(e[last] ** 2)))
    return rms_last / rms_first if rms_first > 0.0 else (0.0 if rms_last == 0.0 else float("inf"))


def largest_voltage(time: np.ndarray, signals: Mapping[str, np.ndarray],
                    units: Mapping[str, str | None]) -> dict[str, str | float | None]:
    """{signal, value_v, time_s} of the largest |value| among the signals declared in volts."""
    best = {"signal": None, "value_v": 0.0, "time_s": None}
    for name, values in signals.items():
        if units.get(name) != "V" or not np.size(values):
            continue
        k = int(np.argmax(np.abs(values)))
        if best["signal"] is None or abs(values[k]) > abs(best["value_v"]):
            best = {"signal": name, "value_v": float(values[k]), "time_s": float(time[k])}
    return best


def shortfall(time: ArrayLike, step: float, f0: float) -> str | None:
    """Why a run of these samples is too short for its metrics, or None: the window after
    SETTLE_S must hold one period of the reference f0 [Hz] (the harmonic fit's least window,
    results.harmonic_fit), or 2 samples without a reference."""
    settled = int(np.count_nonzero(np.asarray(time) >= SETTLE_S))
    if settled >= 2 and (f0 <= 0.0 or settled * step * f0 >= 1.0):
        return None
    need = f"one {f0:g} Hz period ({1.0 / f0:.4g} s)" if f0 > 0.0 else "2 samples"
    least = SETTLE_S + (1.0 / f0 if f0 > 0.0 else step)
    return (f"the run is too short for its metrics: they need {need} after the {SETTLE_S:g} s "
            f"settling time (--stop-time >= {least:.4g} s)")


def classify(stopped: str, time: ArrayLike, e: ArrayLike, u_p: ArrayLike, u_max: float, step: float = TS,
             f0: float = 0.0) -> tuple[str, dict[str, float | str | None]]:
    """(status, evidence): ``stopped`` is the master's status ('ok' or 'diverged');
    evidence holds the clip fraction, the growth ratio and, for a run too short for its
    metrics (``shortfall``), the reason, behind the label."""
    clipped = clip_fraction(time, u_p, u_max)
    growth = growth_ratio(time, e)
    short = shortfall(time, step, f0)
    evidence = {"clip_fraction": clipped, "growth_ratio": growth, "too_short": short}
    if stopped == "diverged":
        return "diverged", evidence
    if short is not None:
        return "too-short", evidence
    if growth is not None and growth > GROWTH_FACTOR:
        return "growing", evidence
    if clipped >= SATURATED_FRACTION:
        return "saturated", evidence
    return "ok", evidence
