"""``orchestrator.run``: one topology, end to end, returning arrays.

Builds missing FMUs, applies the experiment settings to the instances,
runs the master and (with ``out``) writes <out>/<topology>.csv and .json.
"""
import math
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from components import cores, paper
from components.validation import finite, non_negative, positive, step_count

from . import outcome
from .defaults import DEFAULTS
from .master import CoSimulation
from .results import error_metrics, write_csv, write_json
from .topologies import COLUMNS, TOPOLOGIES, VARIANTS



@dataclass
class RunResult:
    topology: str
    signals: dict          # column -> array; time [s], signals in V (displacement um)
    status: dict           # 'status' ok|diverged, wall_time, ... (the JSON record)
    metrics: dict


def resolve(name, overrides=None):
    """(Topology, overrides) for a topology name or a variant of one (topologies.VARIANTS)."""
    if name in VARIANTS:
        name, settings = VARIANTS[name]
        overrides = {**settings, **(overrides or {})}
    if name not in TOPOLOGIES:
        raise ValueError(f"unknown topology '{name}' "
                         f"(choose from {', '.join(list(TOPOLOGIES) + list(VARIANTS))})")
    return TOPOLOGIES[name](), overrides


def ensure_fmus(fmu_dir, native=False):
    """{model: path}: the pythonfmu FMUs in fmu_dir, each rebuilt alone when missing or
    stale (source digest), or with ``native`` the self-contained C FMUs in
    fmu_dir/native, built when missing or stale."""
    fmu_dir = Path(fmu_dir)
    if native:
        from components.native_build import ensure_native
        return {p.stem: p for p in ensure_native(fmu_dir / "native")}
    from components.build import ensure_built     # here: the analysis imports run without pythonfmu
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
    and values, checked by building its numeric core (components.cores) before anything runs."""
    for name, block in topology.blocks.items():
        cores.make(block.model, {**block.parameters, **parameters.get(name, {})}, name)


def run(topology="rdob1", stop_time=DEFAULTS["stop_time"], ref_freq=DEFAULTS["ref_freq"],
        ref_amp=DEFAULTS["ref_amp"], noise=DEFAULTS["noise"], hysteresis=DEFAULTS["hysteresis"],
        seed=DEFAULTS["seed"], master=DEFAULTS["master"], step=DEFAULTS["step"], out=None, fmu_dir="fmus", overrides=None,
        junctions=True, bound=DEFAULTS["bound"], progress=None, native=False, executor="auto"):
    """Co-simulate one topology; returns a RunResult (and writes files with ``out``).

    ``overrides`` = {instance: {parameter: value}} on top of the topology's
    and the experiment's values; ``bound`` [V] is the runaway bound on every
    voltage; ``progress(k, n)`` is called every 1000 steps; ``native`` runs the
    self-contained C FMUs (fmu_dir/native) instead of the pythonfmu ones; ``executor``
    'auto', 'c' or 'python' picks the step loop (CoSimulation.run). The run's
    ``status`` (ok, saturated, growing, diverged) and its criteria are in
    the record; every metric is computed whatever the status.
    """
    label = topology
    topo, overrides = resolve(topology, overrides)
    topology = topo.name
    check_experiment(stop_time, ref_freq, ref_amp, noise, seed, step)
    params = experiment_overrides(topo, ref_freq, ref_amp, noise, hysteresis, seed, overrides)
    check_parameters(topo, params)
    paths = ensure_fmus(fmu_dir, native)
    bound = positive("bound", bound)
    sim = CoSimulation(topo, paths, mode=master, junctions=junctions, overrides=params)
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
    metrics = error_metrics(signals["time"], signals["e"], step)
    if "reset_count" in signals:
        metrics["reset_count"] = int(signals["reset_count"][-1])
    _label_outcome(record, metrics, signals, raw, sim.units)
    record["run"] = label
    if out is not None:
        write_csv(Path(out) / f"{label}.csv", signals)
        write_json(Path(out) / f"{label}.json", record)
    return RunResult(label, signals, record, metrics)


def _label_outcome(record, metrics, signals, raw, units):
    """Status (orchestrator.outcome) and the metrics behind it, into record and metrics."""
    plants = [e for e in record["instances"].values() if e["model"] == "PiezoPlant"]
    u_max = plants[0]["parameters"]["u_max"] if plants else math.inf
    status, evidence = outcome.classify(record["status"], signals["time"], signals["e"],
                                        signals["u_p"], u_max)
    record["status"] = status
    record["status_criteria"] = {"bound_v": record["bound"], "u_max_v": u_max, **outcome.CRITERIA}
    u_p = np.abs(signals["u_p"])
    metrics.update(clip_fraction=evidence["clip_fraction"], growth_ratio=evidence["growth_ratio"],
                   max_abs_u_p_v=float(u_p.max()) if u_p.size else 0.0,
                   largest_internal=outcome.largest_voltage(raw["time"], raw, units))
    record["metrics"] = metrics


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
    simulated = (status["steps"] - 1) * step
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
