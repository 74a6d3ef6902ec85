"""``rdob sweep SPEC.toml --out DIR``: every point of a spec (orchestrator.sweep.spec), run on Dask.

Engine: a LocalCluster of one single-threaded worker process per core, started
and stopped here, or an existing cluster (``scheduler``). The client reads the
FMU files and sends their bytes to every worker, present and future, in a
worker plugin (FMUCache): each worker writes them into a local cache folder
named by their digest and runs its points from there, so that workers on
other machines need no shared file system. Each point is one
``orchestrator.run`` with its own FMU instances.

Output in DIR: points.jsonl (one line per finished point, appended as they
finish: what a rerun resumes from), results.csv and results.parquet (one
row per point of the spec, in spec order), sweep.json (the spec, the package
versions, the counts) and a heat map per swept pair (sweep_figures).

A point that fails (an exception in the run, a worker lost) is retried once,
preferably on another worker; if it fails again it is recorded with its
reason. A rerun skips the points whose point_id (the hash of the point's
parameters) is in points.jsonl without an error, and retries the others.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import os
import sys
import tempfile
import time
import uuid
from importlib import metadata
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from components.build.files import strict_json, write_atomically

from .spec import HARMONICS, METRICS, SpecError, check_parameters, harmonic_column, harmonic_of, load, points

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Sequence

    from distributed import Client
    from fmpy.model_description import ModelVariable

    from ..experiment import RunResult
    from .spec import Point, Spec

    Row = dict[str, Any]
    Outcome = dict[str, Any]       # {'row': ..., 'worker': ...} or {'error': ..., 'worker': ...}
    Recorder = Callable[[Point, Outcome, int], None]

EVENT_TOPIC = "rdob-sweep"
FAILED = "failed"
TRIES = 2
"""Attempts per point: the first and one retry."""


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


def run_point(point: Point, key: str, token: str) -> Outcome:
    """On a worker: one orchestrator.run of ``point`` with the FMUs of bundle ``key``.
    Returns {'row': {...}} or {'error': reason}; never raises for a failing run."""
    address = None
    try:
        from distributed import get_worker
        worker = get_worker()
        address = worker.address
        worker.log_event(EVENT_TOPIC, {"token": token, "point_id": point.point_id})
    except ValueError:                 # not on a worker (called directly)
        pass
    folder = cache_root() / key
    if not (folder / "complete").exists():
        return {"error": f"FMU cache {folder} missing on this worker (plugin not set up)", "worker": address}
    from ..experiment import Experiment, run
    try:
        result = run(Experiment.of(point.topology, fmu_dir=str(folder), overrides=point.overrides, **point.settings))
    except Exception as exc:           # FMI error, bad value, ...: a result of the sweep
        return {"error": f"{type(exc).__name__}: {_one_line(exc)}", "worker": address}
    return {"row": outcome_columns(result), "worker": address}


def outcome_columns(result: RunResult) -> Row:
    """A RunResult as table columns: status, every metric (largest_internal flattened as
    largest_internal_<key>, harmonics_nm2 as harmonics_nm2.<k>), wall_time, guid_<model>."""
    row = {"status": result.status["status"]}
    for name, value in result.metrics.items():
        if name == "largest_internal":
            row |= {f"largest_internal_{k}": v for k, v in value.items()}
        elif name == HARMONICS:
            row |= {harmonic_column(k): v for k, v in value.items()}
        else:
            row[name] = value
    row["wall_time"] = result.status["wall_time"]
    for entry in result.status["instances"].values():
        if "guid" in entry:
            row[f"guid_{entry['model']}"] = entry["guid"]
    return row


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# --- the sweep -------------------------------------------------------------------------
def prepare(spec_path: str | Path,
            fmu_dir: str | Path = "fmus") -> tuple[Spec, list[Point], dict[str, bytes], dict[str, ModelVariable]]:
    """(spec, points, files): the spec read and checked against the topologies and the FMUs'
    model descriptions before anything runs; the FMU bundle the points need."""
    from ..cosim.info import read_description
    from ..experiment import resolve
    spec = load(spec_path)
    topologies = {}
    for name in spec.topologies:
        topologies[name], _ = resolve(name)
    kinds = {spec.settings.get("native", False)} | set(spec.grid.get("native", []))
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
    return spec, points(spec, integer), files, met


def read_done(path: Path) -> dict[str, Row]:
    """{point_id: row} from points.jsonl (the last line of a point wins; a torn line is skipped)."""
    rows = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
                rows[row["point_id"]] = row
            except (ValueError, KeyError, TypeError):
                continue
    return rows


DEFAULT_METRIC = "rms_error_nm"


def check_metric(metric: str | None) -> None:
    """A metric the heat maps can show (None: the default): a metric column, wall_time, or
    harmonics_nm2.<k> (the error power at the k-th harmonic of the reference; empty cells where
    a run has none)."""
    if metric is None or metric in METRICS or metric == "wall_time" or harmonic_of(metric) is not None:
        return
    raise SpecError(f"--metric: unknown metric {metric!r} (metrics: {', '.join(METRICS)}, wall_time, "
                    f"{HARMONICS}.<k> for k = 1, 2, ...)")


def heat_map_metric(spec: Spec, metric: str | None) -> str:
    """The metric the heat maps show: ``metric``, which must be a column of the table; by default
    rms_error_nm, or the spec's first metric when it does not ask for that one."""
    if metric is None:
        if spec.wants(DEFAULT_METRIC):
            return DEFAULT_METRIC
        first = spec.metrics[0]
        return harmonic_column(1) if first == HARMONICS else first
    if metric != "wall_time" and not spec.wants(metric):
        raise SpecError(f"--metric: {metric!r} is not among the spec's metrics ({', '.join(spec.metrics)})")
    return metric


def sweep(spec_path: str | Path, out: str | Path, scheduler: str | None = None, workers: int | None = None,
          fmu_dir: str | Path = "fmus", metric: str | None = None, stream: IO[str] | None = None) -> int:
    """Run the spec into ``out``; returns the exit status (0, or 1 when some point failed).
    The summary line goes to ``stream`` (stdout), the progress bar to stderr on a terminal.
    ``metric``: the heat maps' (heat_map_metric)."""
    stream = stream or sys.stdout
    check_metric(metric)
    spec, todo_points, files, met = prepare(spec_path, fmu_dir)
    metric = heat_map_metric(spec, metric)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "points.jsonl"
    done = {pid: row for pid, row in read_done(journal).items() if row.get("status") != FAILED}
    todo = [p for p in todo_points if p.point_id not in done]
    from ..progress import Points
    progress = Points(len(todo_points), len(todo_points) - len(todo))
    started = time.monotonic()
    timing = {"cluster_seconds": 0.0, "points_seconds": 0.0}
    try:
        if todo:
            with journal.open("a") as sink:
                def record(point: Point, result: Outcome, attempts: int) -> None:
                    row = journal_row(point, result, attempts)
                    sink.write(strict_json(row) + "\n")
                    sink.flush()
                    done[point.point_id] = row
                    progress.update(row["status"] == FAILED)
                timing = execute(todo, files, record, scheduler=scheduler, workers=workers)
    finally:
        progress.close()
        rows = [done.get(p.point_id) or journal_row(p, {"error": "not run (sweep interrupted)"}, 0)
                for p in todo_points]
        write_tables(out, spec, rows)
    from .figures import heat_maps
    figures = heat_maps(out, spec, rows, metric, met)
    failed = sum(r["status"] == FAILED for r in rows)
    write_json_record(out, spec, spec_path, rows, scheduler, {"seconds": time.monotonic() - started,
                                                              "points_run": len(todo), **timing}, figures)
    statuses = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    counts = ", ".join(f"{n} {s}" for s, n in statuses.items())
    print(f"sweep: {len(rows)} points ({counts}); {len(todo_points) - len(todo)} already done, "
          f"{len(todo)} run in {time.monotonic() - started:.1f} s; results in {out}/results.csv, "
          f"results.parquet; {len(figures)} figure(s)", file=stream)
    return 1 if failed else 0


def journal_row(point: Point, result: Outcome, attempts: int) -> Row:
    """One row of the journal (points.jsonl): point_id, topology, the point's names, every outcome column,
    attempts, error. It keeps every metric (a rerun asking for more finds them); the tables
    take the spec's (columns)."""
    row = {"point_id": point.point_id, "topology": point.topology, **point.values}
    if "row" in result:
        outcome = result["row"]
        row["status"] = outcome["status"]
        row |= {m: outcome.get(m) for m in METRICS}
        row["wall_time"] = outcome["wall_time"]
        row |= {k: v for k, v in outcome.items() if k.startswith("guid_") or harmonic_of(k) is not None}
        error = None
    else:
        row["status"] = FAILED
        row |= {m: None for m in METRICS}
        row["wall_time"] = None
        error = result["error"]
    row |= {"worker": result.get("worker"), "attempts": attempts, "error": error}
    return row


# --- Dask ------------------------------------------------------------------------------
def execute(todo: Sequence[Point], files: dict[str, bytes], record: Recorder, scheduler: str | None = None,
            workers: int | None = None) -> dict[str, float]:
    """Run the points on Dask; ``record(point, result, attempts)`` for each, as they finish.
    Returns {'cluster_seconds': start-up and connection, 'points_seconds': the points}."""
    import dask
    from distributed import Client, LocalCluster
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    cluster = None
    begin = time.monotonic()
    try:
        if scheduler is None:
            # the local scheduler runs here: a point that kills its worker is tried on one more
            with dask.config.set({"distributed.scheduler.allowed-failures": TRIES - 1}):
                cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                                       processes=True, host="127.0.0.1", dashboard_address=None,
                                       silence_logs=logging.CRITICAL)   # shutdown races log ERRORs
            client = Client(cluster)
        else:
            client = Client(scheduler, timeout="30s")
        with client:
            ready = time.monotonic()
            n = len(client.scheduler_info()["workers"])
            _submit_all(client, todo, files, record)
            return {"workers": n, "cluster_seconds": ready - begin, "points_seconds": time.monotonic() - ready}
    finally:
        if cluster is not None:
            cluster.close()
        quiet.setLevel(level)


def _submit_all(client: Client, todo: Sequence[Point], files: dict[str, bytes], record: Recorder) -> None:
    from distributed import as_completed
    plugin = FMUCache(files)
    client.register_plugin(plugin, name=f"rdob-fmu-cache-{plugin.key[:16]}")
    token = uuid.uuid4().hex
    starts = {}                        # point_id -> workers that started it (the workers' events)

    def started(event: tuple[float, Any]) -> None:
        msg = event[1]
        if isinstance(msg, dict) and msg.get("token") == token:
            starts.setdefault(msg["point_id"], []).append(msg.get("worker"))
    client.subscribe_topic(EVENT_TOPIC, started)
    by_key, tries = {}, {}

    def submit(point: Point, avoid: str | None = None) -> Any:
        tries[point.point_id] = tries.get(point.point_id, 0) + 1
        others = [w for w in client.scheduler_info()["workers"] if w != avoid] if avoid else None
        future = client.submit(run_point, point, plugin.key, token, pure=False,
                               key=f"rdob-point-{point.point_id}-{tries[point.point_id]}-{token[:8]}",
                               workers=others or None, allow_other_workers=bool(others))
        by_key[future.key] = point
        return future

    pending = as_completed([submit(p) for p in todo])
    for future in pending:
        point = by_key.pop(future.key)
        if future.status == "finished":
            result = future.result()
        else:
            try:
                exc = future.exception()
            except Exception as other:     # cancelled
                exc = other
            result = {"error": f"worker lost: {_one_line(exc)}" if type(exc).__name__ == "KilledWorker"
                      else f"{type(exc).__name__}: {_one_line(exc)}"}
        future.release()
        ran_on = list(starts.get(point.point_id, ()))
        # a rerun the scheduler made by itself after losing a worker counts as an attempt
        attempts = max(tries[point.point_id], len(ran_on))
        if "error" in result and attempts < TRIES:
            pending.add(submit(point, avoid=result.get("worker") or (ran_on[-1] if ran_on else None)))
            continue
        if not result.get("worker") and ran_on:
            result["worker"] = ran_on[-1]
        record(point, result, attempts)
    client.unsubscribe_topic(EVENT_TOPIC)


# --- tables ----------------------------------------------------------------------------
def columns(spec: Spec, rows: Sequence[Row]) -> list[str]:
    """Column order: point_id, topology, the spec's names, status, the spec's metrics (metric_columns),
    wall_time, GUIDs, worker, attempts, error."""
    guids = sorted({k for r in rows for k in r if k.startswith("guid_")})
    return (["point_id", "topology"] + spec.columns + ["status"] + metric_columns(spec, rows)
            + ["wall_time"] + guids + ["worker", "attempts", "error"])


def metric_columns(spec: Spec, rows: Sequence[Row]) -> list[str]:
    """The metrics the spec asks for, in its order; harmonics_nm2 stands for harmonics_nm2.1, .2, ...,
    as many as the row with the most."""
    order = max((harmonic_of(k) or 0 for r in rows for k in r), default=0)
    names = []
    for metric in spec.metrics:
        group = [harmonic_column(k) for k in range(1, order + 1)] if metric == HARMONICS else [metric]
        names += [name for name in group if name not in names]
    return names


def write_tables(out: Path, spec: Spec, rows: Sequence[Row]) -> None:
    names = columns(spec, rows)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    for row in rows:
        writer.writerow(["" if row.get(n) is None else _csv(row.get(n)) for n in names])
    write_atomically(out / "results.csv", buffer.getvalue().encode())
    import pyarrow as pa
    import pyarrow.parquet as pq
    arrays = [_arrow([row.get(n) for row in rows], pa) for n in names]
    table = pa.Table.from_arrays(arrays, names=names)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomically(out / "results.parquet", sink.getvalue().to_pybytes())


def _csv(value: Any) -> Any:
    return repr(value) if isinstance(value, float) else value


def _arrow(values: list[Any], pa: Any) -> Any:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, pa.bool_())
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, pa.int64())
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    return pa.array([None if v is None else str(v) for v in values], pa.string())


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


def write_json_record(out: Path, spec: Spec, spec_path: str | Path, rows: Sequence[Row], scheduler: str | None,
                      timing: dict[str, float], figures: list[str]) -> None:
    statuses = {}
    for r in rows:
        statuses[r["status"]] = statuses.get(r["status"], 0) + 1
    summary = {"spec": spec.raw, "spec_file": str(spec_path), "points": len(rows), "statuses": statuses,
              "columns": columns(spec, rows), "engine": {"scheduler": scheduler or "LocalCluster"},
              "timing": timing, "figures": figures, "versions": versions(),
              "python": sys.version.split()[0]}
    write_atomically(out / "sweep.json", (strict_json(summary, indent=2) + "\n").encode())


__all__ = ["sweep", "SpecError", "prepare", "run_point", "read_table"]
