"""Progress bars on stderr, drawn by tqdm: a long run's simulated seconds with its real-time factor and
the time left (``RunProgress``), a sweep's points with points/s, failures and the time left (``Points``),
the report's sections (``Stages``). Where stderr is not a terminal (a pipe, a log file, a test capturing
it) nothing is written and tqdm is not even imported."""
from __future__ import annotations

import sys
import time
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:
    from tqdm import tqdm

RUN_MIN_STEPS = 30000
"""Runs of fewer communication steps (3 s simulated at 10 kHz) get no bar: they end before one would help."""

_LEFT = "{desc}: {percentage:3.0f}%|{bar}| "
"""Each bar's left: its label, the percentage done and the bar; after it, what was done of how much,
the time elapsed and the estimated time left [h:m:s], and the rate."""


class _Bar:
    """One tqdm bar on ``stream`` (default stderr), opened when the subclass wants it and never when the
    stream is not a terminal; ``close`` clears it."""

    def __init__(self, stream: IO[str] | None) -> None:
        self.stream = stream or sys.stderr
        self.bar: tqdm | None = None
        self.off = not self.stream.isatty()

    def _open(self, **options: object) -> tqdm:
        from tqdm import tqdm     # here: only a terminal pays for its import
        self.bar = tqdm(file=self.stream, leave=False, dynamic_ncols=True, **options)
        return self.bar

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class RunProgress(_Bar):
    """``progress(k, n)`` of orchestrator.run (step k of n, every 1000 steps) as simulated seconds of a
    ``step`` [s] each, with the real-time factor RTF (simulated s per wall s since the bar appeared) and the
    time left; only runs of RUN_MIN_STEPS steps or more."""

    def __init__(self, label: str, step: float, stream: IO[str] | None = None) -> None:
        super().__init__(stream)
        self.label, self.step = label, step
        self.k0, self.t0 = 0, 0.0          # step and wall clock [s] where the bar appeared

    def draws(self, n: int) -> bool:
        """Whether a run of n steps gets a bar. Where it gets none, the run is better started without this
        progress: the C loop then returns to Python once per block of the sink (10 000 steps) instead of every
        1000 steps, and a thread that takes the rows meanwhile (orchestrator.observer.sink.InBackground) holds up
        fewer of those returns."""
        return not self.off and n >= RUN_MIN_STEPS

    def __call__(self, k: int, n: int) -> None:
        if self.bar is None:
            if self.off or n < RUN_MIN_STEPS:
                self.off = True
                return
            self._open(desc=self.label, total=n - 1, initial=k, unit="", unit_scale=self.step,
                       bar_format=_LEFT + "{n:.1f}/{total:.1f} s simulated [{elapsed}<{remaining}{postfix}]")
            self.k0, self.t0 = k, time.perf_counter()
            return
        wall = time.perf_counter() - self.t0
        if wall > 0:
            self.bar.set_postfix_str(f"RTF {(k - self.k0) * self.step / wall:.1f}", refresh=False)
        self.bar.update(k - self.bar.n)


class Points(_Bar):
    """A sweep's ``total`` points, ``skipped`` of them done before (resumed): the bar appears at once,
    ``update`` once per point finished, with whether it failed."""

    def __init__(self, total: int, skipped: int, label: str = "sweep", stream: IO[str] | None = None) -> None:
        super().__init__(stream)
        self.failed = 0
        if not self.off:
            self._open(desc=label, total=total, initial=skipped, unit=" points",
                       bar_format=_LEFT + "{n}/{total} [{elapsed}<{remaining}, {rate_noinv_fmt}{postfix}]")

    def update(self, failed: bool) -> None:
        self.failed += failed
        if self.bar is None:
            return
        if failed:
            self.bar.set_postfix_str(f"{self.failed} failed", refresh=False)
        self.bar.update(1)


class Stages(_Bar):
    """``progress(i, n, name)``: stage i of n, called ``name``, begins (the report's sections)."""

    def __init__(self, label: str, stream: IO[str] | None = None) -> None:
        super().__init__(stream)
        self.label = label

    def __call__(self, i: int, n: int, name: str) -> None:
        if self.off:
            return
        if self.bar is None:
            self._open(desc=self.label, total=n, unit=" sections",
                       bar_format=_LEFT + "{n}/{total} [{elapsed}{postfix}]")
        self.bar.n = i
        self.bar.set_postfix_str(name)           # redraws: stages are few and long
