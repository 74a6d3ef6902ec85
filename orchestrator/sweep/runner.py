"""``rdob sweep SPEC.toml --out DIR``: every point of a spec (orchestrator.sweep.spec), run on Dask.

Engine: a LocalCluster of one single-threaded worker process per core, started
and stopped here, or an existing cluster (``scheduler``). The client reads the
FMU files and sends their bytes to every worker, present and future, in a
worker plugin (FMUCache): each worker writes them into a local cache folder
named by their digest and runs its points from there, so that workers on
other machines need no shared file system. Each point is one
``orchestrator.run``; a Dask task runs up to CHUNK_MAX points in turn
(chunk_size), a few tasks per worker in flight. A point computes only the
metrics the spec asks for (run_metrics; the harmonic fit is most of a short
point's metrics).

Output in DIR: points.jsonl (one line per finished point, appended as they
finish: what a rerun resumes from), results.csv and results.parquet (one
row per point of the spec, in spec order, streamed from the journal: the
Parquet file in row groups, so that memory stays flat with the number of
points), sweep.json (the spec, the package versions, the counts) and a heat
map per swept pair (sweep_figures).

A point that fails (an exception in the run, a worker lost) is retried once,
preferably on another worker; if it fails again it is recorded with its
reason. A task whose worker is lost is run again by the scheduler; when it
is lost for good, each of its points runs again alone (the lost task is not
an attempt of theirs), so that the one to blame is retried once alone and the
others run as before. A rerun skips the points whose point_id (the
hash of the point's parameters) is in points.jsonl without an error and with
every metric the spec asks for, and runs the others.
"""
from __future__ import annotations

import collections
import contextlib
import csv
import hashlib
import io
import json
import logging
import math
import os
import sys
import tempfile
import time
import uuid
from importlib import metadata
from pathlib import Path
from contextlib import contextmanager
from typing import IO, TYPE_CHECKING, Any

from components.packaging.files import strict_json, umask, write_atomically

from ..observer import metrics as registry
from .spec import METRICS, SpecError, check_parameters, load, points

if TYPE_CHECKING:
    from collections.abc import Callable, Collection, Iterable, Iterator, Sequence

    from distributed import Client
    from fmpy.model_description import ModelVariable

    from ..experiment import RunResult
    from .spec import Point, Spec

    Row = dict[str, Any]
    Outcome = dict[str, Any]       # {'row': ..., 'worker': ...} or {'error': ..., 'worker': ...}
    Recorder = Callable[[Point, Outcome, int], None]

FAILED = "failed"
TRIES = 2
"""Attempts per point: the first and one retry."""
CHUNK_MAX = 25
"""Points per Dask task at most: a task costs the scheduler and client a few ms, a 0.5 s point a few ms
of simulation, so one task per point spent most of a sweep in scheduling; 25 points keep the progress
and a lost task's rerun small."""
TASKS_PER_WORKER = 4
"""Tasks per worker a sweep is cut into (fewer points per task for a small sweep, so that every worker
has some), and in flight at a time."""
WORKER_ENVIRON = {"MALLOC_TRIM_THRESHOLD_": None}
"""The local workers' environment beside Dask's (None: not set). Dask sets MALLOC_TRIM_THRESHOLD_=65536 by
default, which also fixes glibc's mmap threshold at 128 KiB: every larger temporary of a point (its rows, the
FFT's buffers) is then mapped and unmapped anew, page by page, and a point's metrics cost 1.3 ms more CPU.
A point frees what it allocates, so the workers' memory stays flat without it."""
QUIET = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "200ms",
         "distributed.admin.system-monitor.interval": "5s", "distributed.worker.memory.monitor-interval": "1s"}
"""The local cluster's periodic work, for a cluster without a dashboard: Dask's defaults (the workers' statistical
profiler every 10 ms, the event loops' health check every 20 ms, the system monitor every 0.5 s, the memory
monitor every 0.1 s) cost an idle cluster of 2 workers 150 ms of CPU a second, 1.5 ms a point of a sweep at 100
points/s; these, 30 ms. A worker beyond its memory limit is still stopped, within a second."""
ROW_GROUP = 4096
"""Rows per row group of results.parquet: what the tables hold in memory while they are written."""


# --- the FMUs, sent as bytes ---------------------------------------------------------
def bundle(fmu_dir: str | Path, native_kinds: Iterable[bool]) -> dict[str, bytes]:
    """{relative path: bytes} of the FMUs the points need: <model>.fmu (pythonfmu) and/or
    native/<model>.fmu, built in fmu_dir first when missing (or stale, native)."""
    from ..experiment import ensure_fmus
    files = {}
    for native in sorted(native_kinds):
        for model, path in ensure_fmus(fmu_dir, native).items():
            files[f"native/{model}.fmu" if native else f"{model}.fmu"] = Path(path).read_bytes()
    return files


def digest(files: dict[str, bytes]) -> str:
    """The bundle's digest: sha256 over its sorted names and their contents' sha256."""
    h = hashlib.sha256()
    for name in sorted(files):
        h.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return h.hexdigest()


def cache_root() -> Path:
    """The worker-local cache: $RDOB_FMU_CACHE, else <tmp>/rdob-fmu-cache."""
    return Path(os.environ.get("RDOB_FMU_CACHE") or Path(tempfile.gettempdir()) / "rdob-fmu-cache")


def unpack(files: dict[str, bytes], key: str) -> Path:
    """Write the bundle under cache_root()/key (atomically per file, so that worker processes
    sharing a machine may race); returns the folder."""
    folder = cache_root() / key
    for name, data in files.items():
        path = folder / name
        if not (path.exists() and path.stat().st_size == len(data) and path.read_bytes() == data):
            write_atomically(path, data)
    (folder / "complete").write_text(key + "\n")
    return folder


try:
    from distributed.diagnostics.plugin import WorkerPlugin as _WorkerPlugin
except ModuleNotFoundError:            # only the engine needs Dask
    _WorkerPlugin = object


class FMUCache(_WorkerPlugin):
    """Worker plugin carrying the FMU bytes; on every worker it joins, it writes them to the cache."""

    idempotent = True

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files, self.key = files, digest(files)

    def setup(self, worker: Any) -> None:
        unpack(self.files, self.key)


def run_points(chunk: Sequence[Point], key: str, wanted: Collection[str] | None = None) -> list[Outcome]:
    """On a worker: run_point for each point of ``chunk`` in turn (one Dask task: CHUNK_MAX), the worker's
    address and the bundle's folder found once for all of them."""
    place = _place(key)
    return [run_point(point, key, wanted, place) for point in chunk]


def _place(key: str) -> tuple[str | None, Path]:
    """(the worker's address, None when not on a worker; the folder of bundle ``key``)."""
    address = None
    try:
        from distributed import get_worker
        address = get_worker().address
    except (ValueError, ModuleNotFoundError):     # not on a worker (called directly)
        pass
    return address, cache_root() / key


def run_point(point: Point, key: str, wanted: Collection[str] | None = None,
              place: tuple[str | None, Path] | None = None) -> Outcome:
    """On a worker: one orchestrator.run of ``point`` with the FMUs of bundle ``key``, computing the
    metrics ``wanted`` (run's ``metrics``; default all). Returns {'row': {...}} or {'error': reason};
    never raises for a failing run. ``place``: _place(key), when the caller found it."""
    address, folder = place or _place(key)
    if not (folder / "complete").exists():
        return {"error": f"FMU cache {folder} missing on this worker (plugin not set up)", "worker": address}
    from ..experiment import Experiment, run
    kind = folder / "native" if point.settings.get("native") else folder
    try:
        # the client checked these bytes (bundle): they run as they are, not checked against this worker's sources
        result = run(Experiment.of(point.topology, fmu_dir=str(folder), overrides=point.overrides, **point.settings),
                     metrics=wanted, fmus=_bundle_files(kind))
    except Exception as exc:           # FMI error, bad value, ...: a result of the sweep
        return {"error": f"{type(exc).__name__}: {_one_line(exc)}", "worker": address}
    return {"row": outcome_columns(result), "worker": address}


_LISTED: dict[Path, dict[str, Path]] = {}


def _bundle_files(kind: Path) -> dict[str, Path]:
    """{model: FMU file} of an unpacked bundle's folder, listed once (a bundle's folder, named by its digest,
    never changes once complete)."""
    if kind not in _LISTED:
        _LISTED[kind] = {path.stem: path for path in kind.glob("*.fmu")}
    return _LISTED[kind]


def outcome_columns(result: RunResult) -> Row:
    """A RunResult as table columns: status, every metric it has (registry.as_columns: largest_internal
    flattened as largest_internal_<field>, harmonics_nm2 as harmonics_nm2.<k>), wall_time, guid_<model>;
    and ``metrics``, the names of the run's metrics (what a rerun may take from the journal)."""
    row = {"status": result.status["status"], **registry.as_columns(result.metrics)}
    row["wall_time"] = result.status["wall_time"]
    for entry in result.status["instances"].values():
        if "guid" in entry:
            row[f"guid_{entry['model']}"] = entry["guid"]
    row["metrics"] = list(result.metrics)
    return row


def run_metrics(spec: Spec) -> set[str]:
    """The names of orchestrator.run's metrics the spec's columns come from (harmonics_nm2.<k>:
    harmonics_nm2, largest_internal_<field>: largest_internal)."""
    return {(registry.BY_NAME.get(column) or registry.owner(column)).name for column in spec.metrics}


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# --- the sweep -------------------------------------------------------------------------
def prepare(spec_path: str | Path, fmu_dir: str | Path = "fmus",
            native: bool = False) -> tuple[Spec, list[Point], dict[str, bytes], dict[str, ModelVariable]]:
    """(spec, points, files): the spec read and checked against the topologies and the FMUs'
    model descriptions before anything runs; the FMU bundle the points need (``native``: the
    kind of the points whose spec does not set it)."""
    from ..cosim.info import read_description
    from ..experiment import resolve
    spec = load(spec_path)
    topologies = {}
    for name in spec.topologies:
        topologies[name], _ = resolve(name)
    kinds = set(spec.grid.get("native", [])) or {spec.settings.get("native", native)}
    files = bundle(fmu_dir, kinds)
    descriptions = {}
    prefix = "" if False in kinds else "native/"
    with tempfile.TemporaryDirectory() as tmp:
        for name, data in files.items():
            if name.startswith(prefix) and "/" not in name[len(prefix):]:
                path = Path(tmp) / Path(name).name
                path.write_bytes(data)
                descriptions[path.stem] = read_description(str(path))
    met = check_parameters(spec, topologies, descriptions)
    integer = {"seed"} | {name for name, variable in met.items() if variable.type == "Integer"}
    return spec, points(spec, integer, native), files, met


class Journal:
    """points.jsonl: one JSON line per finished point, appended as it finishes (journal_row); the
    last line of a point wins, a torn line is skipped. Held in memory is only where each point's
    last line is and what it says (failed or not, the metrics it has, its status, its shape: the names and
    the types of its values as JSON reads them, and its values of the names ``keep``), so that the journal
    of a sweep of any size costs a few dozen bytes per point, and its tables need not read it twice (summary)."""

    def __init__(self, path: Path, keep: Sequence[str] = ()) -> None:
        self.path, self.keep = path, tuple(keep)
        self.lines: dict[str, tuple[int, int, bool, frozenset[str] | None]] = {}  # offset, size, failed, metrics
        self.seen: dict[str, tuple[int, str, tuple[Any, ...]]] = {}               # shape, status, kept values
        self.shapes: dict[tuple[tuple[str, ...], tuple[type, ...]], int] = {}     # a number for each shape
        self._sets: dict[frozenset[str], frozenset[str]] = {}                      # one copy of each metric set
        self.torn = False
        if path.exists():
            with path.open("rb") as f:
                offset = 0
                for line in f:
                    try:
                        self._index(json.loads(line), offset, len(line))
                    except (ValueError, KeyError, TypeError):
                        pass
                    offset += len(line)
                    self.torn = not line.endswith(b"\n")

    def _index(self, row: Row, offset: int, size: int) -> None:
        """Index a line, ``row`` as JSON reads it."""
        computed = row.get("metrics")          # absent: a line of a sweep that computed every metric
        computed = None if computed is None else self._sets.setdefault(frozenset(computed), frozenset(computed))
        self.lines[row["point_id"]] = (offset, size, row.get("status") == FAILED, computed)
        shape = self.shapes.setdefault((tuple(row), tuple(map(type, row.values()))), len(self.shapes))
        self.seen[row["point_id"]] = (shape, row.get("status"), tuple(row.get(n) for n in self.keep))

    def summary(self, todo: Sequence[Point]) -> tuple[list[tuple[tuple[str, ...], tuple[type, ...]]],
                                                      dict[str, int], list[Row]]:
        """What write_tables' first pass finds in ``rows(todo)``, from the index: (each row shape once, in the
        order they come; {status: count}; every row cut to the names ``keep``)."""
        numbered = list(self.shapes)
        shapes, statuses, kept = {}, {}, []
        for point in todo:
            entry = self.seen.get(point.point_id)
            if entry is None:
                row = journal_row(point, {"error": "not run (sweep interrupted)"}, 0)
                shape, status = (tuple(row), tuple(map(type, row.values()))), row["status"]
                values = tuple(row.get(n) for n in self.keep)
            else:
                shape, status, values = numbered[entry[0]], entry[1], entry[2]
            shapes[shape] = None
            statuses[status] = statuses.get(status, 0) + 1
            kept.append(dict(zip(self.keep, values)))
        return list(shapes), statuses, kept

    def done(self, point_id: str, wanted: Collection[str]) -> bool:
        """True when the point's last line is not a failure and has every metric ``wanted``."""
        entry = self.lines.get(point_id)
        return entry is not None and not entry[2] and (entry[3] is None or entry[3].issuperset(wanted))

    @contextmanager
    def appending(self) -> Iterator[Callable[[Row], None]]:
        """append(row): the row as one line, flushed."""
        with self.path.open("ab") as sink:
            if self.torn:                      # end the torn line: the next one stands alone
                sink.write(b"\n")
                self.torn = False

            offset = sink.seek(0, os.SEEK_END)

            def append(row: Row) -> None:
                nonlocal offset
                text, plain = _line(row)
                data = (text + "\n").encode()
                sink.write(data)
                sink.flush()
                self._index(plain if plain is not None else json.loads(text), offset, len(data))
                offset += len(data)
            yield append

    def rows(self, todo: Sequence[Point], texts: bool = False) -> Iterator[Row]:
        """The journal's row of every point of ``todo`` in turn, read from the file (one not run where it has none);
        with ``texts`` its numbers with a fraction or an exponent as the str the line has (_TEXTS)."""
        decode = _TEXTS.decode if texts else json.loads
        with self.path.open("rb") if self.path.exists() else contextlib.nullcontext() as f:
            for point in todo:
                entry = self.lines.get(point.point_id)
                if entry is None:
                    yield journal_row(point, {"error": "not run (sweep interrupted)"}, 0)
                else:
                    f.seek(entry[0])
                    yield decode(f.read(entry[1]).decode())


_TEXTS = json.JSONDecoder(parse_float=str)
"""A journal line's floats as their text: float.__repr__'s, which json.dumps writes and the csv module writes for
the float, so that the tables write them without formatting them again (float(text) is the float)."""


def _line(row: Row) -> tuple[str, Row | None]:
    """(strict_json of a journal row, the row as JSON reads the text back, or None where that is not known
    without reading it), the common case first: its values are Python scalars and lists of names, and only a
    float that is not finite needs more than json.dumps (a point's 200 values cost 2 ms otherwise)."""
    plain = {k: None if type(v) is float and not math.isfinite(v) else v for k, v in row.items()}
    try:
        text = json.dumps(plain, allow_nan=False)
    except (TypeError, ValueError):    # a numpy scalar or another type: strict_json's conversions
        return strict_json(row), None
    return text, plain if all(type(v) in _AS_READ for v in plain.values()) else None


_AS_READ = {float, int, str, bool, type(None), list, dict}
"""The types JSON reads back as the same type (a float subclass, a tuple may not; a list's or a dict's items
may not either, but no table cell the summary keeps is one)."""


DEFAULT_METRIC = "rms_error_nm"


def check_metric(metric: str | None) -> None:
    """A metric the heat maps can show (None: the default): a metric column, wall_time, or
    harmonics_nm2.<k> (the error power at the k-th harmonic of the reference; empty cells where
    a run has none)."""
    if metric is None or metric in METRICS or metric == "wall_time" or registry.keyed_of(metric) is not None:
        return
    keyed = ", ".join(f"{m.name}.<{'k' if m.indexed else 'instance'}>" for m in registry.REGISTRY if m.keyed)
    raise SpecError(f"--metric: unknown metric {metric!r} (metrics: {', '.join(METRICS)}, wall_time, {keyed})")


def heat_map_metric(spec: Spec, metric: str | None) -> str:
    """The metric the heat maps show: ``metric``, which must be a column of the table; by default
    rms_error_nm, or the spec's first metric when it does not ask for that one."""
    if metric is None:
        if spec.wants(DEFAULT_METRIC):
            return DEFAULT_METRIC
        for first in spec.metrics:             # a keyed metric's first column is known only for indexed keys
            keyed = registry.BY_NAME.get(first)
            if keyed is None or not keyed.keyed:
                return first
            if keyed.indexed:
                return f"{first}.1"
        return "wall_time"
    if metric != "wall_time" and not spec.wants(metric):
        raise SpecError(f"--metric: {metric!r} is not among the spec's metrics ({', '.join(spec.metrics)})")
    return metric


def sweep(spec_path: str | Path, out: str | Path, scheduler: str | None = None, workers: int | None = None,
          fmu_dir: str | Path = "fmus", metric: str | None = None, stream: IO[str] | None = None,
          native: bool = False) -> int:
    """Run the spec into ``out``; returns the exit status (0, or 1 when some point failed).
    ``native``: the C FMUs for the points whose spec does not set native.
    The summary line goes to ``stream`` (stdout), the progress bar to stderr on a terminal.
    ``metric``: the heat maps' (heat_map_metric)."""
    from ..experiment import resolve
    stream = stream or sys.stdout
    check_metric(metric)
    spec, todo_points, files, met = prepare(spec_path, fmu_dir, native)
    metric = heat_map_metric(spec, metric)
    wanted = run_metrics(spec)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    drawn_names = ["topology", "status", *spec.swept, metric]
    journal = Journal(out / "points.jsonl", drawn_names)
    has = {name: wanted & {m.name for m in registry.chosen(resolve(name)[0], None)} for name in spec.topologies}
    todo = [p for p in todo_points if not journal.done(p.point_id, has[p.topology])]   # of the metrics it has
    from ..progress import Points
    progress = Points(len(todo_points), len(todo_points) - len(todo))
    started = time.monotonic()
    timing = {"cluster_seconds": 0.0, "points_seconds": 0.0}
    try:
        if todo:
            with journal.appending() as append:
                def record(point: Point, result: Outcome, attempts: int) -> None:
                    row = journal_row(point, result, attempts)
                    append(row)
                    progress.update(row["status"] == FAILED)
                timing = execute(todo, files, record, scheduler=scheduler, workers=workers, wanted=wanted)
    finally:
        progress.close()
        names, statuses, drawn = write_tables(out, spec, lambda: journal.rows(todo_points), drawn_names,
                                              lambda: journal.rows(todo_points, texts=True),
                                              journal.summary(todo_points))
    from .figures import heat_maps
    figures = heat_maps(out, spec, drawn, metric, met)
    write_json_record(out, spec, spec_path, names, statuses, scheduler,
                      {"seconds": time.monotonic() - started, "points_run": len(todo), **timing}, figures)
    counts = ", ".join(f"{n} {s}" for s, n in statuses.items())
    print(f"sweep: {len(todo_points)} points ({counts}); {len(todo_points) - len(todo)} already done, "
          f"{len(todo)} run in {time.monotonic() - started:.1f} s; results in {out}/results.csv, "
          f"results.parquet; {len(figures)} figure(s)", file=stream)
    return 1 if statuses.get(FAILED) else 0


_FIXED = {"status", "wall_time", "metrics", *METRICS}
"""The columns of outcome_columns that journal_row places itself."""


def journal_row(point: Point, result: Outcome, attempts: int) -> Row:
    """One row of the journal (points.jsonl): point_id, topology, the point's names, every outcome column
    (null for a metric the run did not compute), attempts, error, and ``metrics``, the run's metrics
    (outcome_columns). It keeps every metric the run had (a rerun asking for one of those finds it);
    the tables take the spec's (columns)."""
    row = {"point_id": point.point_id, "topology": point.topology, **point.values}
    if "row" in result:
        outcome = result["row"]
        row["status"] = outcome["status"]
        row |= {m: outcome.get(m) for m in METRICS}
        row["wall_time"] = outcome["wall_time"]
        row |= {k: v for k, v in outcome.items() if k not in _FIXED}         # the GUIDs and the keyed metrics
        error, computed = None, outcome["metrics"]
    else:
        row["status"] = FAILED
        row |= {m: None for m in METRICS}
        row["wall_time"] = None
        error, computed = result["error"], []
    row |= {"worker": result.get("worker"), "attempts": attempts, "error": error, "metrics": computed}
    return row


# --- Dask ------------------------------------------------------------------------------
def chunk_size(points: int, workers: int) -> int:
    """Points per Dask task: TASKS_PER_WORKER tasks per worker, at most CHUNK_MAX points each."""
    return max(1, min(CHUNK_MAX, -(-points // (max(workers, 1) * TASKS_PER_WORKER))))


def execute(todo: Sequence[Point], files: dict[str, bytes], record: Recorder, scheduler: str | None = None,
            workers: int | None = None, wanted: Collection[str] | None = None) -> dict[str, float]:
    """Run the points on Dask, computing the metrics ``wanted`` (run_point); ``record(point, result,
    attempts)`` for each, as their tasks finish. Returns {'workers': their count, 'cluster_seconds':
    start-up and connection, 'points_seconds': the points, 'points_per_task': chunk_size}."""
    import dask
    from distributed import Client, LocalCluster
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    cluster = None
    begin = time.monotonic()
    try:
        if scheduler is None:
            # the local scheduler runs here: a task that kills its worker is tried on one more; the workers keep
            # glibc's own malloc thresholds (WORKER_ENVIRON)
            with dask.config.set({"distributed.scheduler.allowed-failures": TRIES - 1,
                                  "distributed.scheduler.worker-saturation": 1.0,   # a worker holds the task it runs,
                                  # so that a task killing its worker takes no other down with it
                                  **QUIET,
                                  **{f"distributed.nanny.pre-spawn-environ.{k}": v
                                     for k, v in WORKER_ENVIRON.items()}}):
                cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                       processes=True, host="127.0.0.1", dashboard_address=None,
                                       silence_logs=logging.CRITICAL)   # shutdown races log ERRORs
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="30s")
        with client:
            ready = time.monotonic()
            n = len(client.scheduler_info()["workers"])
            size = chunk_size(len(todo), n)
            _submit_all(client, todo, files, record, size, TASKS_PER_WORKER * max(n, 1), wanted)
            return {"workers": n, "cluster_seconds": ready - begin, "points_seconds": time.monotonic() - ready,
                    "points_per_task": size}
    finally:
        if cluster is not None:
            cluster.close()
        quiet.setLevel(level)


def _submit_all(client: Client, todo: Sequence[Point], files: dict[str, bytes], record: Recorder, size: int,
                window: int, wanted: Collection[str] | None) -> None:
    """The points in tasks of ``size``, at most ``window`` of them submitted at a time (the scheduler
    holds no more than that of a large sweep)."""
    from distributed import as_completed
    plugin = FMUCache(files)
    client.register_plugin(plugin, name=f"rdob-fmu-cache-{plugin.key[:16]}")
    token = uuid.uuid4().hex[:8]       # the sweep's, in its tasks' keys
    queue = collections.deque(list(todo[i:i + size]) for i in range(0, len(todo), size))
    by_key, tries = {}, collections.Counter()

    def submit(chunk: list[Point], avoid: str | None = None) -> Any:
        for point in chunk:
            tries[point.point_id] += 1
        first = chunk[0].point_id
        others = [w for w in client.scheduler_info()["workers"] if w != avoid] if avoid else None
        future = client.submit(run_points, chunk, plugin.key, wanted, pure=False,
                               key=f"rdob-points-{first}-{tries[first]}-{len(chunk)}-{token}",
                               workers=others or None, allow_other_workers=bool(others))
        by_key[future.key] = chunk
        return future

    pending = as_completed([submit(queue.popleft()) for _ in range(min(window, len(queue)))])
    for future in pending:
        chunk = by_key.pop(future.key)
        lost = exc = None
        if future.status == "finished":
            try:
                outcomes = future.result()
            except Exception as error:     # finished, but its worker died before its result was fetched, and the
                exc = error                # task run again was lost too
        else:
            try:
                exc = future.exception()
            except Exception as other:     # cancelled
                exc = other
        if exc is not None:
            lost = (f"worker lost: {_one_line(exc)}" if type(exc).__name__ == "KilledWorker"
                    else f"{type(exc).__name__}: {_one_line(exc)}")
        future.release()
        if lost and len(chunk) > 1:
            # which of the task's points killed its workers is not known (a point reports nothing until its task
            # ends: a message per point cost the sweep about 1 ms a point): each runs again alone, so that the one
            # to blame loses only its own task, and the others' lost run does not count as an attempt
            for point in chunk:
                tries[point.point_id] -= 1
            queue.extendleft([point] for point in reversed(chunk))
        else:
            for i, point in enumerate(chunk):
                attempts = tries[point.point_id]
                result = outcomes[i] if lost is None else {"error": lost}
                if "error" in result and attempts < TRIES:
                    pending.add(submit([point], avoid=result.get("worker")))
                    continue
                tries.pop(point.point_id, None)
                record(point, result, attempts)
        while queue and len(by_key) < window:
            pending.add(submit(queue.popleft()))


# --- tables ----------------------------------------------------------------------------
def columns(spec: Spec, rows: Iterable[Row]) -> list[str]:
    """Column order: point_id, topology, the spec's names, status, the spec's metrics (metric_columns),
    wall_time, GUIDs, worker, attempts, error."""
    guids, keys = set(), {}
    for r in rows:
        guids.update(k for k in r if k.startswith("guid_"))
        _seen_keys(keys, r)
    return _columns(spec, guids, keys)


def _seen_keys(keys: dict[str, dict[str, None]], row: Row) -> None:
    """Add the keys of the row's keyed metric columns (name.<key>) to ``keys`` {metric: {key: None}}."""
    for column in row:
        keyed = registry.keyed_of(column)
        if keyed is not None:
            keys.setdefault(keyed[0].name, {})[keyed[1]] = None


def _columns(spec, guids, keys):
    """columns, from the GUID columns and the keys of the keyed metrics seen in the rows."""
    return (["point_id", "topology"] + spec.columns + ["status"] + _metric_columns(spec, keys)
            + ["wall_time"] + sorted(guids) + ["worker", "attempts", "error"])


def metric_columns(spec: Spec, rows: Iterable[Row]) -> list[str]:
    """The metrics the spec asks for, in its order; a keyed metric stands for its columns: harmonics_nm2
    for harmonics_nm2.1, .2, ..., as many as the row with the most; reset_counts for reset_counts.<instance>
    of every instance the rows have, in the order they come."""
    keys = {}
    for r in rows:
        _seen_keys(keys, r)
    return _metric_columns(spec, keys)


def _metric_columns(spec, keys):
    names = []
    for metric in spec.metrics:
        keyed = registry.BY_NAME.get(metric)
        if keyed is not None and keyed.keyed:
            seen = keys.get(metric, {})
            order = range(1, max(map(int, seen), default=0) + 1) if keyed.indexed else seen
            group = [f"{metric}.{k}" for k in order]
        else:
            group = [metric]
        names += [name for name in group if name not in names]
    return names


def write_tables(out: Path, spec: Spec, rows: Callable[[], Iterable[Row]], keep: Sequence[str] = (),
                 texts: Callable[[], Iterable[Row]] | None = None,
                 seen: tuple[list[tuple[tuple[str, ...], tuple[type, ...]]], dict[str, int], list[Row]] | None = None,
                 ) -> tuple[list[str], dict[str, int], list[Row]]:
    """results.csv and results.parquet from ``rows()`` (one row per point, in spec order; called twice:
    once for the columns and their types, once to write), both streamed, the Parquet file in row
    groups of ROW_GROUP rows. ``texts()``, when given, are the same rows with each float of their JSON as its
    text (Journal.rows' ``texts``), written instead of formatting the floats again: the same files. ``seen``,
    when given, is what the first pass would find (Journal.summary, with ``keep`` the journal's): it is skipped.
    Returns (columns, {status: count}, every row cut to the names ``keep``)."""
    guids, keys, types_seen = set(), {}, {}
    shapes, statuses, kept = seen or _first_pass(rows(), keep)
    keyed = {}                                  # column -> registry.keyed_of(column), once per name
    for row_names, row_types in shapes:
        for name, kind in zip(row_names, row_types):
            if name not in keyed:
                keyed[name] = registry.keyed_of(name)
                if name.startswith("guid_"):
                    guids.add(name)
            if keyed[name] is not None:
                keys.setdefault(keyed[name][0].name, {})[keyed[name][1]] = None
            if kind is not _NONE:
                types_seen.setdefault(name, set()).add(kind)
    names = _columns(spec, guids, keys)
    import pyarrow as pa
    import pyarrow.parquet as pq
    kinds = {name: frozenset(_KINDS.get(t, "other") for t in seen) for name, seen in types_seen.items()}
    types = [_ARROW_TYPES.get(kinds.get(n, frozenset()), "string") for n in names]
    floats = [kinds.get(n) == {"float"} for n in names]      # already what pa.float64 takes, no conversion
    if any(t in (list, dict) for n in names for t in types_seen.get(n, ())):
        texts = None                # a list's or a dict's cell is its str(), with the floats' repr inside
    schema = pa.schema([(n, getattr(pa, t)()) for n, t in zip(names, types)])
    with _atomic_file(out / "results.csv") as csv_file, _atomic_file(out / "results.parquet") as parquet_file:
        text = io.TextIOWrapper(csv_file, encoding="utf-8", newline="")
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(names)
        parquet = pq.ParquetWriter(parquet_file, schema)
        group = []

        def flush() -> None:
            values = [list(column) for column in zip(*group)] if group else [[] for _ in names]
            arrays = [pa.array(v, pa.float64()) if plain and not texts else _arrow(v, t, pa)   # texts: float()
                      for v, t, plain in zip(values, types, floats)]
            parquet.write_table(pa.Table.from_arrays(arrays, schema=schema))
            group.clear()
        for row in (texts or rows)():
            cells = [row.get(n) for n in names]
            writer.writerow(cells)           # csv writes None as "" and a float as its repr, the text json wrote
            group.append(cells)
            if len(group) == ROW_GROUP:
                flush()
        if group or not statuses:
            flush()
        parquet.close()
        text.flush()
        text.detach()
    return names, statuses, kept


def _first_pass(rows: Iterable[Row], keep: Sequence[str]) -> tuple[list[tuple[tuple[str, ...], tuple[type, ...]]],
                                                                   dict[str, int], list[Row]]:
    """(each row shape once, in the order they come; {status: count}; every row cut to the names ``keep``)."""
    shapes, statuses, kept = {}, {}, []
    for row in rows:        # (names, their values' types) of a row: a sweep's rows have a few, and a name's keys
        shapes[tuple(row), tuple(map(type, row.values()))] = None       # then come in the order of the rows
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
        kept.append({n: row.get(n) for n in keep})
    return list(shapes), statuses, kept


@contextmanager
def _atomic_file(path: Path) -> Iterator[IO[bytes]]:
    """A file to stream into, renamed to ``path`` when complete (write_atomically's way, for data that
    does not fit one bytes object)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~umask())
            yield f
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


_NONE = type(None)
_KINDS = {bool: "bool", int: "int", float: "float"}
"""A value's kind by its type (the rows are read from JSON: these, str, list, dict or None)."""


_ARROW_TYPES = {frozenset(): "float64", frozenset({"bool"}): "bool_", frozenset({"int"}): "int64",
                frozenset({"float"}): "float64", frozenset({"int", "float"}): "float64"}
"""A column's Arrow type from the kinds of its values (_KINDS); any other mix is a string column."""


def _arrow(values: list[Any], kind: str, pa: Any) -> Any:
    """A column as the Arrow array of ``kind``; float64 takes ints and floats' texts too (float(text), correctly
    rounded like json's parse: the same float)."""
    if kind == "float64":
        values = [None if v is None else float(v) for v in values]
    elif kind == "string":
        values = [None if v is None else str(v) for v in values]
    return pa.array(values, getattr(pa, kind)())


def read_table(path: str | Path) -> dict[str, list[Any]]:
    """results.parquet as {column: list} (for tests and scripts)."""
    import pyarrow.parquet as pq
    return pq.read_table(path).to_pydict()


def versions() -> dict[str, str | None]:
    out = {}
    for package in ("rdob-cosim", "numpy", "scipy", "fmpy", "pythonfmu", "dask", "distributed", "pyarrow",
                    "matplotlib"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = None
    return out


def write_json_record(out: Path, spec: Spec, spec_path: str | Path, names: list[str], statuses: dict[str, int],
                      scheduler: str | None, timing: dict[str, float], figures: list[str]) -> None:
    summary = {"spec": spec.raw, "spec_file": str(spec_path), "points": sum(statuses.values()),
               "statuses": statuses, "columns": names, "engine": {"scheduler": scheduler or "LocalCluster"},
               "timing": timing, "figures": figures, "versions": versions(),
               "python": sys.version.split()[0]}
    write_atomically(out / "sweep.json", (strict_json(summary, indent=2) + "\n").encode())


__all__ = ["sweep", "SpecError", "prepare", "run_point", "run_points", "read_table"]
