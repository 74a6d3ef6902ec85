"""``orchestrator.run``: one topology, end to end, returning arrays.

Builds missing FMUs, applies the experiment settings to the instances,
runs the master and (with ``out``) streams <out>/<run>.csv (or .parquet) and
writes <out>/<run>.json and <out>/<run>.cpsd.csv (the error's cumulative PSD,
orchestrator.observer.results), the set moved into place as one unit.
"""
import math
import sys
import time as clock
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from components.model import cores, paper
from components.model.validation import finite, non_negative, positive, step_count

from .cosim import interrupt
from .observer import outcome, output, sink
from .defaults import DEFAULTS
from .cosim.master import CoSimulation
from .cosim.me_master import MeSimulation
from .observer.results import CPSD_COLUMNS, cpsd_bytes, harmonic_count, spectral_analysis
from .topologies import COLUMNS, TOPOLOGIES, VARIANTS, with_dob_input



@dataclass
class RunResult:
    topology: str
    signals: dict          # column -> array; time [s], signals in V (displacement um)
    status: dict           # 'status' ok|diverged, wall_time, ... (the JSON record)
    metrics: dict
    cpsd: tuple = None     # (f [Hz], cumulative error power [nm^2]) as in <run>.cpsd.csv


def resolve(name, overrides=None, dob_input="commanded"):
    """(Topology, overrides) for a topology name or a variant of one (topologies.VARIANTS), its
    DOB fed ``dob_input`` (topologies.with_dob_input)."""
    if name in VARIANTS:
        name, settings = VARIANTS[name]
        extra = overrides or {}     # per parameter: --set cglp.reset_band on a variant keeps its gamma
        overrides = {inst: {**settings.get(inst, {}), **extra.get(inst, {})} for inst in {**settings, **extra}}
    if name not in TOPOLOGIES:
        raise ValueError(f"unknown topology '{name}' "
                         f"(choose from {', '.join(list(TOPOLOGIES) + list(VARIANTS))})")
    return with_dob_input(TOPOLOGIES[name](), dob_input), overrides


def ensure_fmus(fmu_dir, native=False):
    """{model: path}: the pythonfmu FMUs in fmu_dir or, with ``native``, the self-contained C
    FMUs in fmu_dir/native, each built alone when missing and rebuilt (named on stderr) when
    stale or damaged; FMUFileError for a file that is not rdob-cosim's or cannot be told to be
    (components.build.fmu_check.verdict)."""
    fmu_dir = Path(fmu_dir)
    if native:
        from components.build.native_build import ensure_native
        return {p.stem: p for p in ensure_native(fmu_dir / "native")}
    from components.build.pythonfmu_build import ensure_built  # here: the analysis imports run without pythonfmu
    return {p.stem: p for p in ensure_built(fmu_dir)}


def experiment_overrides(topology, ref_freq, ref_amp, noise, hysteresis, seed, overrides=None):
    """Instance parameters set by the experiment, merged with user ``overrides``."""
    merged = {"reference": {"frequency": ref_freq, "amplitude": ref_amp},
              "plant": {"noise_std": noise, "hysteresis": bool(hysteresis), "seed": int(seed)}}
    for name, params in (overrides or {}).items():
        if name not in topology.blocks:
            raise ValueError(f"no instance '{name}' in topology '{topology.name}' "
                             f"(has: {', '.join(topology.blocks)})")
        merged[name] = {**merged.get(name, {}), **params}
    return merged


def check_experiment(stop_time, ref_freq, ref_amp, noise, seed, step):
    """Refuse, in one line, an experiment setting that cannot be run as asked."""
    step_count(step, paper.TS)
    positive("stop time", stop_time)
    try:
        step_count(stop_time, step)
    except ValueError:
        raise ValueError(f"stop time = {stop_time:g} s is not a whole number of steps of {step:g} s") from None
    nyquist = 0.5 / step
    if not non_negative("reference frequency", ref_freq) < nyquist:
        raise ValueError(f"reference frequency = {ref_freq:g} Hz must be below the Nyquist frequency "
                         f"{nyquist:g} Hz of the {step:g} s step")
    finite("reference amplitude", ref_amp)
    non_negative("noise", noise)
    if type(seed) is bool or int(finite("seed", seed)) != seed or not 0 <= seed <= cores.INT32[1]:
        raise ValueError(f"seed = {seed!r} must be an integer in [0, {cores.INT32[1]}] (an FMI Integer)")


def check_parameters(topology, parameters):
    """Every instance's parameters (topology, experiment and overrides merged): names, types
    and values, checked by building its numeric core (components.model.cores) before anything runs."""
    for name, block in topology.blocks.items():
        cores.make(block.model, {**block.parameters, **parameters.get(name, {})}, name)


def run(topology="rdob1", stop_time=DEFAULTS["stop_time"], ref_freq=DEFAULTS["ref_freq"],
        ref_amp=DEFAULTS["ref_amp"], noise=DEFAULTS["noise"], hysteresis=DEFAULTS["hysteresis"],
        seed=DEFAULTS["seed"], master=DEFAULTS["master"], step=DEFAULTS["step"], out=None, fmu_dir="fmus", overrides=None,
        junctions=True, bound=DEFAULTS["bound"], progress=None, native=False,
        executor="auto", record_every=1, record_columns=None, data_format="csv", dob_input="commanded",
        interface=DEFAULTS["interface"], rtol=DEFAULTS["rtol"], atol=DEFAULTS["atol"]):
    """Co-simulate one topology; returns a RunResult (and writes files with ``out``).

    ``overrides`` = {instance: {parameter: value}} on top of the topology's
    and the experiment's values; ``bound`` [V] is the runaway bound on every
    voltage; ``progress(k, n)`` is called every 1000 steps; ``native`` runs the
    self-contained C FMUs (fmu_dir/native) instead of the pythonfmu ones; ``executor``
    'auto', 'c' or 'python' picks the step loop (CoSimulation.run). The run's
    ``status`` (ok, saturated, growing, diverged; interrupted by SIGINT/SIGTERM
    in a streamed run) and its criteria are in the record; every metric is
    computed whatever the status, from every step, whatever is recorded.

    ``record_every`` N keeps rows 0, N, 2N, ... and ``record_columns`` the named
    columns (after time; default all). With ``out`` the rows stream to
    <out>/<run>.csv (``data_format`` 'csv') or .parquet during the run
    (orchestrator.observer.sink), and the pair with <run>.json is moved into place as
    one unit under the folder's lock (orchestrator.observer.output); ``signals`` is
    then empty. Without ``out`` they are returned in ``signals``. A run whose
    record would not fit in memory is refused before it starts. ``dob_input`` 'clipped' feeds
    the DOB the amplifier output plant.u_amp instead of u_p (topologies.with_dob_input; the
    run's name gets '-clipped' where that changes the loop). ``interface`` 'me' integrates the
    native FMUs' Model Exchange interface instead (orchestrator.cosim.me_master, DOP853 with ``rtol``
    and ``atol``; needs ``native`` and the Gauss-Seidel master); the record says ``interface``.
    """
    make = simulation(interface, master, junctions, native, rtol, atol)
    topo, overrides = resolve(topology, overrides, dob_input)
    label = topology if topo.signals.get("u_amp") is None else f"{topology}-clipped"
    topology = topo.name
    check_experiment(stop_time, ref_freq, ref_amp, noise, seed, step)
    params = experiment_overrides(topo, ref_freq, ref_amp, noise, hysteresis, seed, overrides)
    check_parameters(topo, params)
    names = recorded_columns(topo, record_columns)
    every = record_every_n(record_every)
    if data_format not in sink.WRITERS:
        raise ValueError(f"format '{data_format}' is not one of {', '.join(sink.WRITERS)}")
    n = int(round(stop_time / step)) + 1
    f0 = reference_frequency(topo, params)
    check_memory(stop_time, n, len(topo.connections) + len(topo.signals), streamed=out is not None)
    paths = ensure_fmus(fmu_dir, native)
    bound = positive("bound", bound)
    if out is None:
        return _in_memory(label, topo, paths, params, master, make, stop_time, step, bound, progress,
                          seed, native, names, every, executor, f0)
    with output.folder(out):
        staged = output.Staged(out, label, data_format)
        try:
            return _streamed(label, topo, paths, params, master, make, stop_time, step, bound, progress,
                             seed, native, names, every, n, staged, executor, f0)
        finally:
            staged.discard()


def simulation(interface, master, junctions, native, rtol, atol):
    """(topology, paths, parameters) -> the master of ``interface``: CoSimulation ('cs') or
    me_master.MeSimulation ('me'); a combination that cannot run is refused in one line."""
    if interface == "cs":
        return lambda topo, paths, params: CoSimulation(topo, paths, mode=master, junctions=junctions,
                                                        overrides=params)
    if interface != "me":
        raise ValueError(f"interface '{interface}' is not 'cs' or 'me'")
    if not native:
        raise ValueError("--interface me needs --native: only the C FMUs have a Model Exchange interface")
    if master != "gauss-seidel":
        raise ValueError(f"--interface me has no master '{master}': its connections are evaluated "
                         "in dependency order at every solver call")
    rtol, atol = positive("rtol", rtol), positive("atol", atol)
    return lambda topo, paths, params: MeSimulation(topo, paths, overrides=params, rtol=rtol, atol=atol)


def reference_frequency(topo, params):
    """f0 [Hz] whose harmonics the metrics report: the Reference instance's frequency, 0 (none) for a
    topology without an error signal (openloop: the reference is in volts, into the plant)."""
    if topo.signals.get("e") is None or "reference" not in topo.blocks:
        return 0.0
    reference = {**topo.blocks["reference"].parameters, **params.get("reference", {})}
    return float(reference.get("frequency", 0.0))


def _spectra(record, time, e, step, f0):
    """(metrics, cpsd) of the error (results.spectral_analysis); record['spectra'] says how they were made."""
    record["spectra"] = {"reference_frequency_hz": f0, "harmonics": harmonic_count(f0, step),
                         "harmonics_estimator": "joint least squares of e on a constant and cos/sin at every "
                                                "harmonic k f0 below Nyquist; power (a^2 + b^2)/2 [nm^2]",
                         "cpsd": "one-sided periodogram of e [nm] after settling, summed from 0 Hz up [nm^2]"}
    return spectral_analysis(time, e, step, f0)


def recorded_columns(topo, chosen=None):
    """The CSV columns after time: all of the topology's (COLUMNS first), or ``chosen`` in its order."""
    every = list(COLUMNS) + [c for c in topo.signals if c not in COLUMNS]
    if chosen is None:
        return every
    chosen = [c.strip() for c in chosen.split(",")] if isinstance(chosen, str) else list(chosen)
    picked = list(dict.fromkeys(c for c in chosen if c and c != "time"))
    unknown = [c for c in picked if c not in every]
    if unknown:
        raise ValueError(f"--record: no column {', '.join(unknown)} in '{topo.name}' "
                         f"(has: time, {', '.join(every)})")
    return picked


def record_every_n(every):
    if type(every) is bool or int(finite("--record-every", every)) != every or every < 1:
        raise ValueError(f"--record-every = {every!r} must be an integer >= 1")
    return int(every)


def available_memory():
    """Bytes this process may still allocate: MemAvailable, and the address-space and data limits
    (ulimit -v / -d) less what is in use; None where unknown."""
    limits = []
    try:
        with open("/proc/meminfo") as f:
            info = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in f if len(line.split()) > 1}
        limits.append(info["MemAvailable"])
        with open("/proc/self/status") as f:
            status = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in f
                      if line.startswith(("VmSize", "VmData"))}
    except (OSError, KeyError, ValueError):
        return None
    import resource
    for which, used in ((resource.RLIMIT_AS, "VmSize"), (resource.RLIMIT_DATA, "VmData")):
        soft = resource.getrlimit(which)[0]
        if soft != resource.RLIM_INFINITY and used in status:
            limits.append(max(soft - status[used], 0))
    return min(limits)


def check_memory(stop_time, n, width, streamed):
    """Refuse, before the run, a record that would not fit in memory (one line naming --stop-time)."""
    per_step = sink.BYTES_PER_STEP if streamed else 8 * (3 * width + 8)
    what = "e and u_p at every step for the metrics" if streamed else \
        "every signal at every step, in memory; --out streams them to a file"
    need, free = n * per_step, available_memory()
    if free is not None and need > free:
        raise ValueError(f"--stop-time {stop_time:g}: the run would need {_size(need)} of memory ({what}), "
                         f"and {_size(free)} are available")


def _size(count):
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if count < 1024 or unit == "TiB":
            return f"{count:.3g} {unit}"
        count /= 1024


def _in_memory(label, topo, paths, params, master, make, stop_time, step, bound, progress, seed, native,
               names, every, executor, f0):
    sim = make(topo, paths, params)
    try:
        raw, status = sim.run(stop_time, step=step, bound=bound, progress=progress, executor=executor)
        record = _record(topo, sim, params, master, step, stop_time, seed, status)
        record["fmu_kind"] = "native" if native else "pythonfmu"
    finally:
        sim.close()
    signals = {"time": raw["time"]}
    for column in tuple(COLUMNS) + tuple(c for c in topo.signals if c not in COLUMNS):
        port = sim.columns.get(column)
        signals[column] = raw[port] if port else np.zeros_like(raw["time"])
    metrics, cpsd = _spectra(record, signals["time"], signals["e"], step, f0)
    if "reset_count" in signals:
        metrics["reset_count"] = int(signals["reset_count"][-1])
    _label_outcome(record, metrics, signals, outcome.largest_voltage(raw["time"], raw, sim.units))
    record["run"] = label
    kept = {"time": signals["time"][::every], **{c: signals[c][::every] for c in names}}
    return RunResult(label, kept, record, metrics, cpsd)


class _Guarded:
    """The data file's writer, its OSErrors naming the final file (orchestrator.observer.output.Staged.guard)."""

    def __init__(self, rows, staged):
        self.rows, self.staged = rows, staged

    def write(self, block):
        self.staged.guard(self.staged.out / self.staged.data_name, self.rows.write, block)

    def close(self):
        self.staged.guard(self.staged.out / self.staged.data_name, self.rows.close)


def _streamed(label, topo, paths, params, master, make, stop_time, step, bound, progress, seed, native,
              names, every, n, staged, executor, f0):
    sim = make(topo, paths, params)
    stream = None
    try:
        def slot(column):
            port = sim.columns.get(column)
            return sim.slots[port] if port else None
        rows = staged.guard(staged.out / staged.data_name, sink.WRITERS[staged.fmt], staged.data,
                            ["time"] + names, staged.run_id)
        stream = sink.Stream(n, len(sim.slots), step, [(c, slot(c)) for c in names], every,
                             slot("e"), slot("u_p"), slot("reset_count") if "reset_count" in topo.signals else None,
                             [(p, s) for p, s in sim.slots.items() if sim.units.get(p) == "V"],
                             _Guarded(rows, staged))
        start = clock.perf_counter()
        try:
            _, status = sim.run(stop_time, step=step, bound=bound, progress=progress, record=stream,
                                executor=executor)
        except interrupt.Interrupted as stop:
            status = {"status": "interrupted", "signal": stop.signal,
                      "time": (stream.count - 1) * step if stream.count else None,
                      "wall_time": clock.perf_counter() - start, "steps": stream.count, "bound": bound}
        record = _record(topo, sim, params, master, step, stop_time, seed, status)
        record["fmu_kind"] = "native" if native else "pythonfmu"
    finally:
        sim.close()
        if stream is not None:
            stream.close()
    kept = stream.metric_signals()
    metrics, cpsd = _spectra(record, kept["time"], kept["e"], step, f0)
    record["spectra"]["cpsd_file"] = {**staged.extra(f"{label}.cpsd.csv", cpsd_bytes(*cpsd)),
                                      "rows": len(cpsd[0]), "columns": list(CPSD_COLUMNS)}
    if "reset_count" in topo.signals:
        metrics["reset_count"] = stream.reset
    _label_outcome(record, metrics, kept, stream.largest_voltage())
    record["run"] = label
    record["run_id"] = staged.run_id
    record["data"] = staged.data_entry(stream.written, ["time"] + names, every)
    staged.commit(record)
    return RunResult(label, {}, record, metrics, cpsd)


def _label_outcome(record, metrics, signals, largest):
    """Status (orchestrator.observer.outcome) and the metrics behind it, into record and metrics;
    ``signals`` holds time, e and u_p at every step, ``largest`` the largest voltage."""
    plants = [e for e in record["instances"].values() if e["model"] == "PiezoPlant"]
    u_max = plants[0]["parameters"]["u_max"] if plants else math.inf
    status, evidence = outcome.classify(record["status"], signals["time"], signals["e"],
                                        signals["u_p"], u_max, record["step_s"],
                                        record["spectra"]["reference_frequency_hz"])
    if record["status"] != "interrupted":
        record["status"] = status
    record["status_criteria"] = {"bound_v": record["bound"], "u_max_v": u_max, **outcome.CRITERIA}
    u_p = np.abs(signals["u_p"])
    metrics.update(clip_fraction=evidence["clip_fraction"], growth_ratio=evidence["growth_ratio"],
                   max_abs_u_p_v=float(u_p.max()) if u_p.size else 0.0, largest_internal=largest)
    record["metrics"] = metrics
    if evidence["too_short"]:
        record["too_short"] = evidence["too_short"]
    record["null_metrics"] = _null_reasons(metrics, evidence["too_short"])


def _null_reasons(metrics, too_short):
    """{metric: why it is null}: the metrics that are None or not finite (written as null)."""
    reasons = {}
    for key, value in metrics.items():
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            if key == "growth_ratio" and value is None:
                reasons[key] = "the two growth windows overlap (" + outcome.CRITERIA["growing"] + ")"
            elif key == "growth_ratio":
                reasons[key] = "RMS e is 0 over the first growth window"
            elif too_short:
                reasons[key] = too_short
            else:
                reasons[key] = "e is not finite after the settling time (see status)"
    return reasons


def _record(topo, sim, params, master, step, stop_time, seed, status):
    versions = {}
    for package in ("rdob-cosim", "numpy", "scipy", "fmpy", "pythonfmu"):
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    instances = {}
    for name, block in topo.blocks.items():
        entry = {"model": block.model, "parameters": {**block.parameters, **params.get(name, {})}}
        inst = sim.instances.get(name)
        if inst is not None:
            entry["guid"] = inst.description.guid
            entry["parameters"] = {v.name: _start(v) for v in inst.description.modelVariables
                                   if v.causality == "parameter"} | entry["parameters"]
        else:
            entry["computed_as"] = "junction"
        instances[name] = entry
    simulated = max(status["steps"] - 1, 0) * step
    return {"topology": topo.name, "description": topo.description, "master": master,
            "step_s": step, "stop_time_s": stop_time, "seed": seed, "instances": instances,
            "connections": [list(c) for c in topo.connections], "versions": versions,
            "python": sys.version.split()[0],
            "real_time_factor": simulated / status["wall_time"] if status["wall_time"] else math.inf,
            **status}


def _start(variable):
    value = variable.start
    if variable.type == "Real":
        return float(value)
    if variable.type == "Integer":
        return int(value)
    if variable.type == "Boolean":
        return value in (True, "true", "1", 1)
    return value
