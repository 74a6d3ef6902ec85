"""A row sink that streams: what a long run keeps, in bounded memory.

``Stream`` offers the two calls of ``plan.Record`` that the master's loop
(Python or C) uses: it fills ``buffer()`` (a block of rows, one column per
signal slot) and hands it back with ``commit(m)``. Each committed block is (in a
thread of its own while the loop fills the next one, unless the machine is crowded)

* written to the output file at once (``--record-every N`` rows, the
  ``--record`` columns), as CSV or Parquet, so no signal is held in memory;
* reduced to what the metrics need (orchestrator.observer.metrics.SIGNALS):
  the SERIES, e and u_p, at every step (16 bytes a step, preallocated:
  9.6 MB for 60 s at 10 kHz), the last value of the ports read so (every
  CgLp's reset count) and the largest |value| of every voltage, which is
  folded in block by block exactly as ``outcome.largest_voltage`` finds it
  over the whole run.

The metrics of a streamed run therefore equal those of an in-memory run to
the bit, whatever is written. ``commit`` and ``buffer`` also end the run
when a SIGINT/SIGTERM was received (``interrupt.Interrupted``): the rows
committed so far are kept, later commits are ignored.
"""
from __future__ import annotations

import math
import os
import queue
import threading
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..cosim import interrupt
from .metrics import SERIES
from .results import csv_header, csv_lines, float_arrays

if TYPE_CHECKING:
    from pathlib import Path

BYTES_PER_STEP = 8 * (len(SERIES) + 6)
"""Memory a streamed run needs per step, for the metrics: the SERIES kept (e and u_p, 2 x 8 bytes), and at the
end the time axis and the spectrum's temporaries (about 6 arrays of 8 bytes) in
metrics.spectral_analysis; its harmonic fit's block copy of e comes after the spectrum's are freed,
and the CPSD it keeps is at most results.CPSD_MAX_ROWS rows, whatever the run's length."""


class RowWriter(Protocol):
    """Where ``Stream`` writes its rows: CsvRows, ParquetRows, or a wrapper of one. ``rows`` is the sink's
    own buffer, filled anew for the next write: a writer copies what it keeps."""

    def write(self, rows: np.ndarray, /) -> None: ...

    def close(self) -> None: ...


class CsvRows:
    """Rows to a CSV file as ``results.write_csv`` writes them (results.csv_header, then csv_lines)."""

    def __init__(self, path: str | Path, names: Sequence[str], run_id: str) -> None:
        self.path, self.file = path, open(path, "w", newline="")
        self.file.write(csv_header(names))

    def write(self, rows: np.ndarray) -> None:
        self.file.write(csv_lines(rows))

    def close(self) -> None:
        self.file.close()


class ParquetRows:
    """Rows to a Parquet file (pyarrow), one row group per ``GROUP`` rows; the run id in its metadata."""

    GROUP = 8192
    """Rows per row group: 64 KB a column. Groups of 65536 made each write touch fresh memory:
    in a new process, 20000 more rows cost 17 ms instead of 1.6 ms (medians of 7 processes), and
    benchmarks/bench_command.py's native Parquet figure went from RTF 61 to 125."""

    def __init__(self, path: str | Path, names: Sequence[str], run_id: str) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq
        self.pa, self.path, self.names = pa, path, names
        self.schema = schema = pa.schema([(name, pa.float64()) for name in names], metadata={"rdob.run_id": run_id})
        # no dictionary encoding: float signals rarely repeat, and it took 3/4 of the write time
        self.writer = pq.ParquetWriter(str(path), schema, use_dictionary=False)
        self.group = np.empty((0, len(names)), order="F")   # the group's rows so far, column by column
        self.count = 0

    def write(self, rows: np.ndarray) -> None:
        """Copy ``rows`` into the group; a group of GROUP rows or more is written."""
        end = self.count + len(rows)
        if end > len(self.group):                # once for Stream's writes (at most 1000 rows each)
            grown = np.empty((max(end, self.GROUP + 1024), len(self.names)), order="F")
            grown[:self.count] = self.group[:self.count]
            self.group = grown
        self.group[self.count:end] = rows
        self.count = end
        if self.count >= self.GROUP:
            self.flush()

    def flush(self) -> None:
        """Write the group's rows as one row group. pyarrow takes each column from the group's buffer
        (column-major, so each is contiguous), and has encoded it when write_table returns: the buffer is
        then filled anew. One copy a row instead of a list of blocks concatenated per column."""
        if self.count:
            columns = [self.group[:self.count, i] for i in range(len(self.names))]
            self.writer.write_table(self.pa.Table.from_arrays(float_arrays(columns), schema=self.schema))
        self.count = 0

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.writer.close()


WRITERS = {"csv": CsvRows, "parquet": ParquetRows}


class InBackground:
    """Jobs run in a thread of their own, one after the other, while the caller goes on (the C loop and
    pyarrow's encoding both release the GIL, so on a second core a streamed run's file costs the loop no
    time). A job's exception is raised in the caller's thread by the next ``submit``, ``wait`` or ``close``,
    once; the jobs after it are skipped."""

    def __init__(self) -> None:
        self.error, self.raised = None, False
        self.submitted = self.done = 0
        self.jobs: queue.SimpleQueue[Callable[[], object] | None] = queue.SimpleQueue()
        self.finished = threading.Condition()
        self.thread = threading.Thread(target=self._work, name="rdob-stream", daemon=True)
        self.thread.start()

    def _work(self) -> None:
        while (job := self.jobs.get()) is not None:
            if self.error is None:
                try:
                    job()
                except BaseException as exc:        # handed to the caller's thread
                    self.error = exc
            with self.finished:
                self.done += 1
                self.finished.notify_all()

    def _raise(self) -> None:
        if self.error is not None and not self.raised:
            self.raised = True
            raise self.error

    def submit(self, job: Callable[[], object]) -> int:
        """Queue ``job``; returns its number (1, 2, ...) for ``wait``."""
        self._raise()
        self.submitted += 1
        self.jobs.put(job)
        return self.submitted

    def wait(self, number: int | None = None) -> None:
        """Wait until job ``number`` (default: every job submitted) is done."""
        number = self.submitted if number is None else number
        with self.finished:
            self.finished.wait_for(lambda: self.done >= number)
        self._raise()

    def close(self) -> None:
        """Finish the queued jobs and end the thread."""
        if self.thread.is_alive():
            self.jobs.put(None)
            self.thread.join()
        self._raise()


class Inline:
    """InBackground's calls, each job run at once in the caller's thread (its exception raised there)."""

    def submit(self, job: Callable[[], object]) -> int:
        job()
        return 0

    def wait(self, number: int | None = None) -> None:
        pass

    def close(self) -> None:
        pass


def background() -> InBackground | Inline:
    """Where a streamed run takes its blocks: in a thread (InBackground) up to a last minute's load average of
    twice the cores, else in the loop's thread (Inline). On 2 cores, with the loop returning once a block (no
    progress bar), new processes measured the run's RTF 179 in the thread against 125 inline at load average
    2.5, 161 against 131 at 3.5-3.9 (the thread also took less CPU in all); at 11, before that, inline was the
    better (125 against 118). The same file either way."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.inf
    return InBackground() if load <= 2 * (os.cpu_count() or 1) else Inline()


class Stream:
    """The sink of a streamed run (see the module docstring).

    ``n`` steps at most, ``width`` signal slots; ``columns`` [(name, slot or
    None)] written after the time column (None: constant 0); ``every`` keeps
    rows 0, N, 2N, ...; ``series`` {signal: slot or None (constant 0)} the signals
    kept at every step, ``last`` {port: slot} those whose last value is kept
    (``last`` then holds it); ``volts`` [(port, slot)] the voltages whose largest
    value is reported; ``rows`` a CsvRows/ParquetRows or None. The loop fills one block while
    the other's rows are taken in a thread (InBackground, unless the machine is crowded: ``background``), all done by
    the end of the last block's commit.
    """

    CHUNK = 1000
    """Steps whose rows go to the file in one write: the Parquet row groups are made of these writes
    (ParquetRows.GROUP), so the files keep their layout only with this size."""
    BLOCK = 10 * CHUNK
    """Steps the loop fills between commits: the numpy work of a commit (the kept series, the voltages'
    maxima, the rows' columns) once per 10000 steps instead of 1000 costs 50 ms less in 100 s at 10 kHz."""

    def __init__(self, n: int, width: int, step: float, columns: Sequence[tuple[str, int | None]], every: int,
                 series: Mapping[str, int | None], last: Mapping[str, int], volts: Sequence[tuple[str, int]],
                 rows: RowWriter | None) -> None:
        self.step, self.every, self.n, self.rows = step, every, n, rows
        self.blocks = [np.zeros((self.BLOCK, width)), np.zeros((self.BLOCK, width))]   # one filled, one taken
        self.using = [0, 0]                     # per block, the background job that reads it (0: none)
        self.turn = 0                           # the block the loop fills next
        self.background = background()
        self.slots = [s for _, s in columns]
        self.taken = np.array([0 if s is None else s for s in self.slots], dtype=np.intp)   # one fancy index a block
        self.zeros = [i for i, s in enumerate(self.slots, 1) if s is None]
        self.volt_slots = np.array([s for _, s in volts], dtype=np.intp)
        self.series = {name: (np.empty(n), slot) for name, slot in series.items()}
        self.last_slots = dict(last)
        self.last = {port: 0.0 for port in last}
        self.volts = volts
        self.best = np.zeros(len(volts))       # per voltage, its first largest |value| so far (a NaN first of all)
        self.best_at = np.full(len(volts), -1)  # and its step (-1: none yet)
        self.count = 0
        self.written = 0
        # the file's rows of a block, column-major (the writers take columns), one buffer for every block: in a
        # new process a new array per block touches fresh memory, which cost 25 ms a 100 s run
        self.out = np.empty((1 + len(self.slots), -(-self.BLOCK // every))).T
        self.stopped = None

    def buffer(self) -> np.ndarray:
        if self.stopped is None:
            self._check()
        self.background.wait(self.using[self.turn])      # the block free again
        return self.blocks[self.turn]

    def commit(self, m: int) -> None:
        """Take the first m rows of the block last handed out, in the background (``_take``); the run's
        last block (a partial one, or the n-th step) is waited for, so that the loop's time includes it."""
        if self.stopped is not None or m == 0:
            return
        block, k0 = self.blocks[self.turn], self.count
        self.using[self.turn] = self.background.submit(lambda: self._take(block[:m], k0))
        self.turn ^= 1
        self.count += m
        if m < len(block) or self.count >= self.n:
            self.background.wait()
        self._check()

    def _take(self, rows, k0):
        """The block's rows from step k0: the kept series, the last values, the voltages' maxima, the file's rows."""
        m = len(rows)
        for kept, slot in self.series.values():
            kept[k0:k0 + m] = rows[:, slot] if slot is not None else 0.0
        for port, slot in self.last_slots.items():
            self.last[port] = rows[m - 1, slot]
        if self.volts:
            self._fold(rows[:, self.volt_slots], k0)
        if self.rows is not None:
            first = -k0 % self.every
            picked = rows[first::self.every]
            if len(picked):
                k = np.arange(k0 + first, k0 + m, self.every)
                out = self.out[:len(picked)]
                np.multiply(k, self.step, out=out[:, 0])
                np.take(picked, self.taken, axis=1, out=out[:, 1:], mode="clip")   # clip: unbuffered (in range)
                out[:, self.zeros] = 0.0
                cuts = np.searchsorted(k, range(k0 - k0 % self.CHUNK + self.CHUNK, k0 + m, self.CHUNK)).tolist()
                for a, b in zip([0, *cuts], [*cuts, len(out)]):     # the rows of each CHUNK steps, one write
                    if b > a:
                        self.rows.write(out[a:b])
                self.written += len(out)

    def _fold(self, values, k0):
        """Keep, per voltage (column of ``values``, the block from step k0), the first largest |value|, a NaN
        first of all, as np.argmax finds it over the whole run: the block's is np.argmax of its column."""
        found = np.argmax(np.abs(values), axis=0)
        value = values[found, np.arange(values.shape[1])]
        better = (self.best_at < 0) | (~np.isnan(self.best) & (np.isnan(value) | (np.abs(value) > np.abs(self.best))))
        self.best[better], self.best_at[better] = value[better], k0 + found[better]

    def _check(self):
        try:
            interrupt.check()
        except interrupt.Interrupted as stop:
            self.stopped = stop.signal
            raise

    def columns(self, slots: Mapping[str, int], step: float) -> dict[str, np.ndarray]:
        """What the master returns: the time axis (the signals went to the file)."""
        return {"time": np.arange(self.count) * step}

    def metric_signals(self) -> dict[str, np.ndarray]:
        """time and the series of every committed step: what the metrics and outcome.classify read."""
        kept = {name: values[:self.count] for name, (values, _) in self.series.items()}
        return {"time": np.arange(self.count) * self.step, **kept}

    def largest_voltage(self) -> dict[str, str | float | None]:
        """outcome.largest_voltage over the whole run, from the folded maxima (same order, same ties)."""
        best = {"signal": None, "value_v": 0.0, "time_s": None}
        for (port, _), value, k in zip(self.volts, self.best.tolist(), self.best_at.tolist()):
            if k < 0:
                continue
            if best["signal"] is None or abs(value) > abs(best["value_v"]):
                best = {"signal": port, "value_v": value, "time_s": float(k * self.step)}
        return best

    def close(self) -> None:
        """Finish the background's jobs, then close the file (also after a failed job)."""
        try:
            self.background.close()
        finally:
            if self.rows is not None:
                rows, self.rows = self.rows, None
                rows.close()
