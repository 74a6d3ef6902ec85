"""``orchestrator.run``: one experiment (``Experiment``), end to end, returning arrays.

Builds missing FMUs, applies the experiment settings to the instances,
runs the master and (with ``out``) streams <out>/<run>.csv (or .parquet) and
writes <out>/<run>.json and <out>/<run>.cpsd.csv (the error's cumulative PSD,
orchestrator.observer.results), the set moved into place as one unit.
"""
from __future__ import annotations

import functools
import hashlib
import math
import re
import sys
import time as clock
from collections.abc import Callable, Collection, Iterable, Mapping
from dataclasses import KW_ONLY, dataclass, field, fields, replace
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from components.model import cores, paper
from components.model.validation import finite, non_negative, positive, step_count

from .cosim import interrupt
from .cosim.master import CoSimulation
from .defaults import DEFAULTS
from .observer import metrics as registry
from .observer import outcome, output, sink
from .observer.results import CPSD_COLUMNS, cpsd_bytes, harmonic_count
from .topologies import COLUMNS, DOB_INPUTS, TOPOLOGIES, VARIANTS, Block, Topology, with_dob_input

if TYPE_CHECKING:
    from fmpy.model_description import ModelDescription, ModelVariable

Overrides = dict[str, dict[str, Any]]
"""{instance: {parameter: value}}."""
Progress = Callable[[int, int], object]
"""progress(k, n): step k of n done."""


@dataclass
class RunResult:
    topology: str
    signals: dict[str, np.ndarray]  # column -> array; time [s], signals in V (displacement um)
    status: dict[str, Any]          # 'status' ok|diverged, wall_time, ... (the run's summary, as in <run>.json)
    metrics: dict[str, Any]
    cpsd: tuple[np.ndarray, np.ndarray] | None = None   # (f [Hz], cumulative error power [nm^2]) as in <run>.cpsd.csv


@dataclass(frozen=True, kw_only=True)
class ReferenceSignal:
    """The Reference instance's sine: ``frequency`` [Hz] and ``amplitude`` [sensor V]."""
    frequency: float = DEFAULTS["ref_freq"]
    amplitude: float = DEFAULTS["ref_amp"]


@dataclass(frozen=True, kw_only=True)
class Master:
    """How the co-simulation steps: ``mode`` 'gauss-seidel' or 'jacobi' (orchestrator.cosim.master),
    the Sums computed by the master as ``junctions`` or run as FMUs, the step loop ``executor``
    ('auto', 'c' or 'python', CoSimulation.run)."""
    mode: str = DEFAULTS["master"]
    junctions: bool = True
    executor: str = "auto"


@dataclass(frozen=True, kw_only=True)
class Kind:
    """Which FMUs, through which interface: the pythonfmu ones in <fmu_dir> or, ``native``, the
    self-contained C ones in <fmu_dir>/native; ``interface`` 'cs' (co-simulation) or 'me' (the native
    FMUs' Model Exchange, integrated by DOP853 with ``rtol`` and ``atol``, orchestrator.cosim.me_master)."""
    native: bool = False
    interface: str = DEFAULTS["interface"]
    rtol: float = DEFAULTS["rtol"]
    atol: float = DEFAULTS["atol"]


@dataclass(frozen=True, kw_only=True)
class Recording:
    """What is kept of the rows: every ``every``-th, the named ``columns`` after time (default all).
    With ``out`` they stream to <out>/<run>.csv (``data_format`` 'csv') or .parquet during the run;
    without, they are returned in memory."""
    out: str | Path | None = None
    every: int = 1
    columns: str | Iterable[str] | None = None
    data_format: str = "csv"


@dataclass(frozen=True)
class Setup:
    """What an Experiment's checks made of it: the ``topology`` as run (its DOB input applied), every
    instance's ``parameters`` (experiment and overrides merged), the run's ``label``, the recorded
    ``columns``, ``every`` as an integer, the ``bound`` [V], ``rtol`` and ``atol`` as numbers, and
    ``f0`` [Hz], the frequency whose harmonics the metrics report."""
    topology: Topology
    parameters: Overrides
    label: str
    columns: list[str]
    every: int
    bound: float
    rtol: float
    atol: float
    f0: float


_GROUPS = {"reference": ReferenceSignal, "master": Master, "kind": Kind, "recording": Recording}
_KEYWORDS = {"ref_freq": ("reference", "frequency"), "ref_amp": ("reference", "amplitude"),
             "master": ("master", "mode"), "junctions": ("master", "junctions"), "executor": ("master", "executor"),
             "native": ("kind", "native"), "interface": ("kind", "interface"), "rtol": ("kind", "rtol"),
             "atol": ("kind", "atol"), "out": ("recording", "out"), "record_every": ("recording", "every"),
             "record_columns": ("recording", "columns"), "data_format": ("recording", "data_format")}
"""run()'s keyword settings that live in a group of Experiment: keyword -> (group, field)."""


@dataclass(frozen=True)
class Experiment:
    """What one run needs, checked when built: the ``topology`` (a name of TOPOLOGIES or VARIANTS), its
    DOB fed ``dob_input`` (topologies.with_dob_input) and ``overrides`` = {instance: {parameter: value}}
    on top of the topology's and the experiment's values; ``stop_time`` and the communication ``step``
    [s]; the ``reference``; the plant's sensor ``noise`` std [V], ``hysteresis`` and noise ``seed``; the
    runaway ``bound`` [V] on every voltage; the ``master``, the FMUs' ``kind`` (found or built in
    ``fmu_dir``) and the ``recording``; the run's ``name`` (its files' <name>.csv, .json, ...) when
    given, else the topology's (with '-clipped' where ``dob_input`` changes the loop; described_name
    says how the settings differ). A setting that cannot be run as asked is refused, in one line,
    by the constructor; ``setup`` holds what the checks made of it."""
    topology: str = "rdob1"
    _: KW_ONLY
    dob_input: str = DOB_INPUTS[0]
    overrides: Overrides | None = None
    stop_time: float = DEFAULTS["stop_time"]
    step: float = DEFAULTS["step"]
    reference: ReferenceSignal = ReferenceSignal()
    noise: float = DEFAULTS["noise"]
    hysteresis: bool = DEFAULTS["hysteresis"]
    seed: int = DEFAULTS["seed"]
    bound: float = DEFAULTS["bound"]
    master: Master = Master()
    kind: Kind = Kind()
    recording: Recording = Recording()
    fmu_dir: str | Path = "fmus"
    name: str | None = None
    setup: Setup = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rtol, atol = _check_interface(self.kind, self.master.mode)
        topo, overrides = resolve(self.topology, self.overrides, self.dob_input)
        check_experiment(self.stop_time, self.reference.frequency, self.reference.amplitude, self.noise,
                         self.seed, self.step)
        check_within_bound(positive("bound", self.bound), self.reference.amplitude, self.noise)
        params = experiment_overrides(topo, self.reference.frequency, self.reference.amplitude, self.noise,
                                      self.hysteresis, self.seed, overrides)
        check_parameters(topo, params)
        columns = recorded_columns(topo, self.recording.columns)
        every = record_every_n(self.recording.every)
        if self.recording.data_format not in sink.WRITERS:
            raise ValueError(f"format '{self.recording.data_format}' is not one of {', '.join(sink.WRITERS)}")
        label = self.topology if topo.signals.get("u_amp") is None else f"{self.topology}-clipped"
        label = label if self.name is None else check_name(self.name)
        object.__setattr__(self, "setup", Setup(topo, params, label, columns, every, positive("bound", self.bound),
                                                rtol, atol, reference_frequency(topo, params)))

    @classmethod
    def of(cls, experiment: Experiment | str | None = None, **settings: Any) -> Experiment:
        """``experiment`` itself, or the Experiment of the topology named ``experiment`` (or by the
        setting ``topology``) with run()'s keyword settings: the fields of Experiment and ref_freq,
        ref_amp (ReferenceSignal), master, junctions, executor (Master), native, interface, rtol, atol (Kind),
        out, record_every, record_columns, data_format (Recording)."""
        if isinstance(experiment, Experiment):
            if settings:
                raise TypeError(f"settings beside an Experiment ({', '.join(settings)}): "
                                "use dataclasses.replace on it")
            return experiment
        flat, grouped = {}, {}
        for key, value in settings.items():
            if key in _KEYWORDS:
                group, name = _KEYWORDS[key]
                grouped.setdefault(group, {})[name] = value
            elif key in _init_fields(cls) and key not in _GROUPS:
                flat[key] = value
            else:
                raise TypeError(f"unknown experiment setting '{key}'")
        if experiment is not None:
            flat["topology"] = experiment
        return cls(**flat, **{group: _GROUPS[group](**values) for group, values in grouped.items()})

    @property
    def steps(self) -> int:
        """Communication steps from 0 to stop_time."""
        return round(self.stop_time / self.step)


@functools.lru_cache(maxsize=8)
def _init_fields(cls: type) -> frozenset[str]:
    """The names of a dataclass's fields its constructor takes (dataclasses.fields costs a sweep point 30 us)."""
    return frozenset(f.name for f in fields(cls) if f.init)


NAME_LIMIT = 200
"""Characters of a run's name at most: <name>.cpsd.csv stays within the 255 bytes of a file name."""
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]")


def check_name(name: str) -> str:
    """``name`` if it can name a run's files in any folder on any file system, else ValueError."""
    if not isinstance(name, str) or not name or name[0] in ".-" or _UNSAFE.search(name) or len(name) > NAME_LIMIT:
        raise ValueError(f"--name {name!r}: a run's name is up to {NAME_LIMIT} letters, digits and . _ = + - "
                         "(not starting with . or -), as it names its files")
    return name


def described_name(experiment: Experiment) -> str:
    """The run's name that says how it differs from its topology as named: the topology's name
    (or its variant's, '-clipped' where the DOB input changes the loop), then +<setting>=<value> for
    each of master, step, ref-freq, ref-amp, noise, seed, hysteresis, interface that is not its default,
    and +<instance>.<parameter>=<value> for each override the topology (or variant) does not have, e.g.
    rdob1+master=jacobi+cglp.gamma=0.5. Safe as a file name; a longer one than NAME_LIMIT keeps its
    start and a hash of the whole."""
    e = experiment
    base = e.topology if e.setup.topology.signals.get("u_amp") is None else f"{e.topology}-clipped"
    name = _UNSAFE.sub("_", "+".join([base, *differences(e)]))
    if len(name) > NAME_LIMIT:
        name = f"{name[:NAME_LIMIT - 17]}+{hashlib.sha256(name.encode()).hexdigest()[:16]}"
    return name


def differences(experiment: Experiment) -> list[str]:
    """<setting>=<value> for each setting of ``experiment`` that is not the default, then
    <instance>.<parameter>=<value> for each override its topology (or variant) does not have."""
    e = experiment
    settings = (("master", e.master.mode, DEFAULTS["master"]), ("step", e.step, DEFAULTS["step"]),
                ("ref-freq", e.reference.frequency, DEFAULTS["ref_freq"]),
                ("ref-amp", e.reference.amplitude, DEFAULTS["ref_amp"]), ("noise", e.noise, DEFAULTS["noise"]),
                ("seed", e.seed, DEFAULTS["seed"]), ("hysteresis", e.hysteresis, DEFAULTS["hysteresis"]),
                ("interface", e.kind.interface, DEFAULTS["interface"]))
    parts = [f"{key}={_value_text(value)}" for key, value, default in settings if value != default]
    topo, own = resolve(e.topology)
    for instance, params in sorted((e.overrides or {}).items()):
        block = topo.blocks.get(instance)
        for parameter, value in sorted(params.items()):
            known = {**(block.parameters if block else {}), **(own or {}).get(instance, {})}
            if parameter not in known or known[parameter] != value:
                parts.append(f"{instance}.{parameter}={_value_text(value)}")
    return parts


def _value_text(value: object) -> str:
    """A setting's value in a run's name: true/false, an integer, or the shortest text of the float."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        short = format(value, "g")
        return short if float(short) == value else repr(value)
    return str(value)


def resolve(name: str, overrides: Overrides | None = None,
            dob_input: str = "commanded") -> tuple[Topology, Overrides | None]:
    """(Topology, overrides) for a topology name or a variant of one (topologies.VARIANTS), its
    DOB fed ``dob_input`` (topologies.with_dob_input)."""
    if name in VARIANTS:
        name, settings = VARIANTS[name]
        extra = overrides or {}     # per parameter: --set cglp.reset_band on a variant keeps its gamma
        overrides = {inst: {**settings.get(inst, {}), **extra.get(inst, {})} for inst in {**settings, **extra}}
    if name not in TOPOLOGIES:
        raise ValueError(f"unknown topology '{name}' "
                         f"(choose from {', '.join(list(TOPOLOGIES) + list(VARIANTS))})")
    return with_dob_input(built(name), dob_input), overrides


_BUILT: dict[Callable[[], Topology], Topology] = {}
"""Each topology as its function of TOPOLOGIES built it, once per process (keyed by the function, so that
one replaced in TOPOLOGIES is built anew)."""


def built(name: str) -> Topology:
    """The topology TOPOLOGIES[name]() gives, built once per process (rdob1's designs, their matrix
    exponentials, cost a sweep point 0.6 ms), as a copy whose blocks and signals are its own: a caller
    changing them changes only its copy."""
    make = TOPOLOGIES[name]
    topo = _BUILT.get(make)
    if topo is None:
        topo = _BUILT[make] = make()
    return replace(topo, blocks={k: Block(b.model, dict(b.parameters)) for k, b in topo.blocks.items()},
                   signals=dict(topo.signals))


def ensure_fmus(fmu_dir: str | Path, native: bool = False) -> dict[str, Path]:
    """{model: path}: the pythonfmu FMUs in fmu_dir or, with ``native``, the self-contained C
    FMUs in fmu_dir/native, each built alone when missing and rebuilt (named on stderr) when
    stale or damaged; FMUFileError for a file that is not rdob-cosim's or cannot be told to be
    (components.packaging.fmu_check.verdict). A ``fmu_dir`` that does not exist is named on stderr
    as it is created; one that is a file is refused (FMUFileError)."""
    fmu_dir = fmu_folder(fmu_dir)
    if native:
        from components.packaging.native_build import ensure_native
        return {p.stem: p for p in ensure_native(fmu_dir / "native")}
    from components.packaging.pythonfmu_build import ensure_built  # here: the analysis imports run without pythonfmu
    return {p.stem: p for p in ensure_built(fmu_dir)}


def fmu_folder(fmu_dir: str | Path) -> Path:
    """``fmu_dir`` as a Path, created (and named on stderr: a typo would go unnoticed) when missing;
    FMUFileError, in one line, when it or a folder above it is a file."""
    from components.packaging.fmu_check import FMUFileError
    fmu_dir = Path(fmu_dir)
    if fmu_dir.is_dir():
        return fmu_dir
    blocking = next((p for p in (fmu_dir, *fmu_dir.parents) if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        what = "is a file" if blocking == fmu_dir else f"is under {blocking}, a file"
        raise FMUFileError(f"--fmu-dir {fmu_dir}: {what}, not a folder for the FMUs")
    print(f"rdob: --fmu-dir {fmu_dir} does not exist: creating it and building the FMUs there", file=sys.stderr)
    fmu_dir.mkdir(parents=True, exist_ok=True)
    return fmu_dir


def experiment_overrides(topology: Topology, ref_freq: float, ref_amp: float, noise: float, hysteresis: bool,
                         seed: int, overrides: Overrides | None = None) -> Overrides:
    """Instance parameters set by the experiment, merged with user ``overrides``."""
    merged = {"reference": {"frequency": ref_freq, "amplitude": ref_amp},
              "plant": {"noise_std": noise, "hysteresis": bool(hysteresis), "seed": int(seed)}}
    for name, params in (overrides or {}).items():
        if name not in topology.blocks:
            raise ValueError(f"no instance '{name}' in topology '{topology.name}' "
                             f"(has: {', '.join(topology.blocks)})")
        merged[name] = {**merged.get(name, {}), **params}
    return merged


def check_experiment(stop_time: float, ref_freq: float, ref_amp: float, noise: float, seed: int,
                     step: float) -> None:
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


def check_within_bound(bound: float, ref_amp: float, noise: float) -> None:
    """Refuse a reference amplitude or a sensor noise std [V] beyond the runaway ``bound``: the
    signal alone would end the run as diverged, or overflow the loop's arithmetic to inf before
    (the controller's 778x gain on 1e308 V), which the run would then report far from its cause."""
    for option, value in (("--ref-amp", ref_amp), ("--noise", noise)):
        if abs(value) > bound:
            raise ValueError(f"{option} {value:g} V is beyond the runaway bound of {bound:g} V (--bound) on every "
                             f"signal in volts, and the amplifier gives at most +-{paper.AMPLIFIER_LIMIT:g} V")


_CHECKED = set()
"""(model, instance, parameters with their types) whose core was built without complaint: a
sweep's points share most of them, and building the cores was a third of a run's overhead."""


def check_parameters(topology: Topology, parameters: Overrides) -> None:
    """Every instance's parameters (topology, experiment and overrides merged): names, types
    and values, checked by building its numeric core (components.model.cores) before anything runs."""
    for name, block in topology.blocks.items():
        merged = {**block.parameters, **parameters.get(name, {})}
        try:
            key = (block.model, name, tuple(sorted((k, type(v), v) for k, v in merged.items())))
            hash(key)
        except TypeError:           # an unhashable value: checked every time
            key = None
        if key is None or key not in _CHECKED:
            try:
                with np.errstate(over="raise", invalid="raise"):    # an overflow in numpy scalars raises too
                    cores.make(block.model, merged, name)
            except (OverflowError, FloatingPointError):     # e.g. a frequency of 1e200 rad/s squared
                given = ", ".join(f"{k} = {v:g}" for k, v in parameters.get(name, {}).items()
                                  if isinstance(v, float))
                raise ValueError(f"{name}: its parameters overflow {block.model}'s coefficients beyond the range "
                                 f"of a double{': ' + given if given else ''}") from None
            if key is not None and len(_CHECKED) < 100_000:
                _CHECKED.add(key)


def run(experiment: Experiment | str | None = None, *, progress: Progress | None = None,
        metrics: Iterable[str] | None = None, fmus: Mapping[str, str | Path] | None = None,
        **settings: Any) -> RunResult:
    """Co-simulate one Experiment; returns a RunResult (and writes files with ``recording.out``).

    ``experiment`` is an Experiment, or a topology name (default rdob1) with run()'s keyword
    settings (Experiment.of: ``run("rdob1", stop_time=0.5, native=True)``). ``progress(k, n)`` is
    called every 1000 steps. The run's ``status`` (ok, saturated, growing, diverged; interrupted by
    SIGINT/SIGTERM in a streamed run) and its criteria are in the summary; every metric is computed
    whatever the status, from every step, whatever is recorded. ``metrics`` (default all): the names
    of the metrics to compute (orchestrator.observer.metrics.REGISTRY; ValueError for another); the
    periodogram and the harmonic fit run only for the ones they give (a streamed run keeps its CPSD
    file), the others come with the status.
    ``fmus`` = {model: FMU file} runs those files as they are (checked by the caller: a sweep's
    workers run the bytes its client checked) instead of ensure_fmus(fmu_dir).

    With ``recording.out`` the rows stream to <out>/<run>.csv or .parquet during the run
    (orchestrator.observer.sink), and the pair with <run>.json is moved into place as one unit under
    the folder's lock (orchestrator.observer.output); ``signals`` is then empty. Without, they are
    returned in ``signals``. A run whose rows would not fit in memory is refused before it starts.
    The run's name gets '-clipped' where ``dob_input`` 'clipped' changes the loop; the summary says
    ``interface``.
    """
    experiment = Experiment.of(experiment, **settings)
    setup, out = experiment.setup, experiment.recording.out
    n = experiment.steps + 1
    check_memory(experiment.stop_time, n, len(setup.topology.connections) + len(setup.topology.signals),
                 streamed=out is not None)
    paths = ensure_fmus(experiment.fmu_dir, experiment.kind.native) if fmus is None else fmus
    wanted = None if metrics is None else registry.check_names(metrics)
    if out is None:
        return _in_memory(experiment, paths, progress, wanted)
    with output.folder(out):
        staged = output.Staged(out, setup.label, experiment.recording.data_format)
        try:
            return _streamed(experiment, paths, progress, staged, wanted)
        finally:
            staged.discard()


def _check_interface(kind: Kind, mode: str) -> tuple[float, float]:
    """(rtol, atol) of ``kind``; a combination of interface, FMUs and master that cannot run is
    refused in one line."""
    if kind.interface == "cs":
        return kind.rtol, kind.atol
    if kind.interface != "me":
        raise ValueError(f"interface '{kind.interface}' is not 'cs' or 'me'")
    if not kind.native:
        raise ValueError("--interface me needs --native: only the C FMUs have a Model Exchange interface, "
                         "the pythonfmu ones have none")
    if mode != "gauss-seidel":
        raise ValueError(f"--interface me has no master '{mode}': its connections are evaluated "
                         "in dependency order at every solver call")
    return positive("rtol", kind.rtol), positive("atol", kind.atol)


def simulation(experiment: Experiment, paths: Mapping[str, Path]) -> CoSimulation:
    """The master of the experiment's interface on the FMUs ``paths``: CoSimulation ('cs') or
    me_master.MeSimulation ('me')."""
    setup = experiment.setup
    topology = observed_topology(setup.topology)
    if experiment.kind.interface == "cs":
        return CoSimulation(topology, paths, mode=experiment.master.mode,
                            junctions=experiment.master.junctions, overrides=setup.parameters)
    from .cosim.me_master import MeSimulation     # here: only Model Exchange needs its solver (scipy)
    return MeSimulation(topology, paths, overrides=setup.parameters, rtol=setup.rtol, atol=setup.atol)


def observed_topology(topo: Topology) -> Topology:
    """``topo`` with a signal for every port the metrics read that it does not record (registry.ports_needed:
    each CgLp's reset_count), so that the master gives it a slot; the recorded columns stay the topology's."""
    missing = [p for p in registry.ports_needed(topo) if p not in topo.signals.values()]
    if not missing:
        return topo
    return replace(topo, signals={**topo.signals, **{p: p for p in missing}})


def reference_frequency(topo: Topology, params: Overrides) -> float:
    """f0 [Hz] whose harmonics the metrics report: the Reference instance's frequency, 0 (none) for a
    topology without an error signal (openloop: the reference is in volts, into the plant)."""
    if topo.signals.get("e") is None or "reference" not in topo.blocks:
        return 0.0
    reference = {**topo.blocks["reference"].parameters, **params.get("reference", {})}
    return float(reference.get("frequency", 0.0))


def recorded_columns(topo: Topology, chosen: str | Iterable[str] | None = None) -> list[str]:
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


def record_every_n(every: int) -> int:
    if type(every) is bool or int(finite("--record-every", every)) != every or every < 1:
        raise ValueError(f"--record-every = {every!r} must be an integer >= 1")
    return int(every)


def available_memory() -> int | None:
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


_FREE = []
"""[when, bytes]: the last available_memory() that check_memory read."""
FREE_FRESH_S = 1.0
"""Seconds a reading stands for a run that needs at most a quarter of it (reading /proc costs 0.3 ms a run)."""
FREE_SMALL_S = 10.0
"""Seconds it stands for a run that needs at most 1/64 of it (a sweep's points: /proc read at most every 10 s)."""


def check_memory(stop_time: float, n: int, width: int, streamed: bool) -> None:
    """Refuse, before the run, rows that would not fit in memory (one line naming --stop-time)."""
    per_step = sink.BYTES_PER_STEP if streamed else 8 * (3 * width + 8)
    what = "e and u_p at every step for the metrics" if streamed else \
        "every signal at every step, in memory; --out streams them to a file"
    need = n * per_step
    now = clock.monotonic()
    if _FREE and need <= _FREE[1] / 4 and (now - _FREE[0] < FREE_FRESH_S
                                           or (now - _FREE[0] < FREE_SMALL_S and need <= _FREE[1] / 64)):
        return                     # far within what was free a moment ago: a sweep's next point
    free = available_memory()
    if free is not None:
        _FREE[:] = [now, free]
    if free is not None and need > free:
        raise ValueError(f"--stop-time {stop_time:g}: the run would need {_size(need)} of memory ({what}), "
                         f"and {_size(free)} are available")


def _size(count: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if count < 1024 or unit == "TiB":
            return f"{count:.3g} {unit}"
        count /= 1024


def _in_memory(experiment: Experiment, paths: Mapping[str, Path], progress: Progress | None,
               wanted: set[str] | None = None) -> RunResult:
    setup, step = experiment.setup, experiment.step
    sim = simulation(experiment, paths)
    try:
        raw, status = sim.run(experiment.stop_time, step=step, bound=setup.bound, progress=progress,
                              executor=experiment.master.executor)
        summary = _summary(experiment, sim, status)
    finally:
        sim.close()
    signals = {"time": raw["time"]}
    for column in tuple(COLUMNS) + tuple(c for c in setup.topology.signals if c not in COLUMNS):
        port = sim.columns.get(column)
        signals[column] = raw[port] if port else np.zeros_like(raw["time"])
    last = {port: raw[port][-1] for port in registry.reset_ports(setup.topology)}
    metrics, cpsd = _observe(summary, experiment, signals, last,
                             outcome.largest_voltage(raw["time"], raw, sim.units), wanted)
    summary["run"] = setup.label
    every = setup.every
    kept = {"time": signals["time"][::every], **{c: signals[c][::every] for c in setup.columns}}
    return RunResult(setup.label, kept, summary, metrics, cpsd)


class _Guarded:
    """The data file's writer, its OSErrors naming the final file (orchestrator.observer.output.Staged.guard)."""

    def __init__(self, rows: Any, staged: output.Staged) -> None:
        self.rows, self.staged = rows, staged

    def write(self, block: Any) -> None:
        self.staged.guard(self.staged.out / self.staged.data_name, self.rows.write, block)

    def close(self) -> None:
        self.staged.guard(self.staged.out / self.staged.data_name, self.rows.close)


def _streamed(experiment: Experiment, paths: Mapping[str, Path], progress: Progress | None,
              staged: output.Staged, wanted: set[str] | None = None) -> RunResult:
    setup, step, names = experiment.setup, experiment.step, experiment.setup.columns
    sim = simulation(experiment, paths)
    stream = None
    try:
        def slot(column: str) -> int | None:
            port = sim.columns.get(column)
            return sim.slots[port] if port else None
        rows = staged.guard(staged.out / staged.data_name, sink.WRITERS[staged.fmt], staged.data,
                            ["time"] + names, staged.run_id)
        stream = sink.Stream(experiment.steps + 1, len(sim.slots), step, [(c, slot(c)) for c in names], setup.every,
                             {signal: slot(signal) for signal in registry.SERIES},
                             {port: sim.slots[port] for port in registry.reset_ports(setup.topology)},
                             [(p, s) for p, s in sim.slots.items() if sim.units.get(p) == "V"],
                             _Guarded(rows, staged))
        start = clock.perf_counter()
        try:
            _, status = sim.run(experiment.stop_time, step=step, bound=setup.bound, progress=progress,
                                record=stream, executor=experiment.master.executor)
        except interrupt.Interrupted as stop:
            status = {"status": "interrupted", "signal": stop.signal,
                      "time": (stream.count - 1) * step if stream.count else None,
                      "wall_time": clock.perf_counter() - start, "steps": stream.count, "bound": setup.bound}
        summary = _summary(experiment, sim, status)
    finally:
        sim.close()
        if stream is not None:
            stream.close()
    metrics, cpsd = _observe(summary, experiment, stream.metric_signals(), stream.last, stream.largest_voltage(),
                             wanted, made={"periodogram"})                  # the CPSD file needs it
    summary["spectra"]["cpsd_file"] = {**staged.extra(f"{setup.label}.cpsd.csv", cpsd_bytes(*cpsd)),
                                       "rows": len(cpsd[0]), "columns": list(CPSD_COLUMNS)}
    summary["run"] = setup.label
    summary["run_id"] = staged.run_id
    summary["data"] = staged.data_entry(stream.written, ["time"] + names, setup.every)
    staged.commit(summary)
    return RunResult(setup.label, {}, summary, metrics, cpsd)


def _observe(summary: dict[str, Any], experiment: Experiment, signals: Mapping[str, np.ndarray],
             last: Mapping[str, float], largest: dict[str, Any], wanted: set[str] | None,
             made: Collection[str] = ()) -> tuple[dict[str, Any], tuple[np.ndarray, np.ndarray] | None]:
    """(metrics, cpsd): the status (orchestrator.observer.outcome) and the metrics of the registry
    (orchestrator.observer.metrics: ``wanted``, the free ones and those of the analyses ``made``),
    into summary. ``signals`` holds time and the registry's SERIES at every step, ``last`` the last
    value of the ports the registry reads so, ``largest`` the largest voltage; cpsd is None when the
    periodogram was not made (``made`` makes it)."""
    setup, step = experiment.setup, summary["step_s"]
    summary["spectra"] = {"reference_frequency_hz": setup.f0, "harmonics": harmonic_count(setup.f0, step),
                          "harmonics_estimator": "joint least squares of e on a constant and cos/sin at every "
                                                 "harmonic k f0 below Nyquist; power (a^2 + b^2)/2 [nm^2]",
                          "cpsd": "one-sided periodogram of e [nm] after settling, summed from 0 Hz up [nm^2]"}
    plants = [e for e in summary["instances"].values() if e["model"] == "PiezoPlant"]
    u_max = plants[0]["parameters"]["u_max"] if plants else math.inf
    status, evidence = outcome.classify(summary["status"], signals["time"], signals["e"],
                                        signals["u_p"], u_max, step, setup.f0)
    if summary["status"] != "interrupted":
        summary["status"] = status
    summary["status_criteria"] = {"bound_v": summary["bound"], "u_max_v": u_max, **outcome.CRITERIA}
    observed = registry.Observed(signals["time"], signals["e"], signals["u_p"], step, setup.f0,
                                 registry.resets_of(last), largest, evidence)
    metrics = registry.compute(registry.chosen(setup.topology, wanted, made), observed)
    cpsd = observed.error.cpsd if made or observed.error.periodogram_made else None
    summary["metrics"] = metrics
    if evidence["too_short"]:
        summary["too_short"] = evidence["too_short"]
    summary["null_metrics"] = _null_reasons(metrics, evidence["too_short"])
    return metrics, cpsd


def _null_reasons(metrics: Mapping[str, Any], too_short: str | None) -> dict[str, str]:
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


def _summary(experiment: Experiment, sim: CoSimulation, status: dict[str, Any]) -> dict[str, Any]:
    """The run's summary (<run>.json) so far: the experiment, every instance's parameters and GUID,
    the package versions, the master's ``status``, the FMUs' kind."""
    topo, params, step = experiment.setup.topology, experiment.setup.parameters, experiment.step
    versions = dict(_versions())
    instances = {}
    for name, block in topo.blocks.items():
        entry = {"model": block.model, "parameters": {**block.parameters, **params.get(name, {})}}
        inst = sim.instances.get(name)
        if inst is not None:
            entry["guid"] = inst.description.guid
            entry["parameters"] = _parameter_starts(inst.description) | entry["parameters"]
        else:
            entry["computed_as"] = "junction"
        instances[name] = entry
    simulated = max(status["steps"] - 1, 0) * step
    return {"topology": topo.name, "description": topo.description, "master": experiment.master.mode,
            "step_s": step, "stop_time_s": experiment.stop_time, "seed": experiment.seed, "instances": instances,
            "connections": [list(c) for c in topo.connections], "versions": versions,
            "python": sys.version.split()[0],
            "real_time_factor": simulated / status["wall_time"] if status["wall_time"] else math.inf,
            **status, "fmu_kind": "native" if experiment.kind.native else "pythonfmu"}


_VERSIONS = {}


def _versions() -> dict[str, str | None]:
    """{package: version or None} of the packages a run's summary names, read once per process
    (the five packages' metadata cost ~3 ms a run)."""
    if not _VERSIONS:
        for package in ("rdob-cosim", "numpy", "scipy", "fmpy", "pythonfmu"):
            try:
                _VERSIONS[package] = metadata.version(package)
            except metadata.PackageNotFoundError:
                _VERSIONS[package] = None
    return _VERSIONS


_STARTS: dict[int, tuple[ModelDescription, dict[str, Any]]] = {}


def _parameter_starts(description: ModelDescription) -> dict[str, Any]:
    """{parameter: start value} of a model description, read once per description (a run's 100 parameters
    cost 0.3 ms); the caller merges it into a new dict."""
    kept = _STARTS.get(id(description))
    if kept is None or kept[0] is not description:
        if len(_STARTS) >= 64:
            _STARTS.clear()
        kept = _STARTS[id(description)] = (description, {v.name: _start(v) for v in description.modelVariables
                                                         if v.causality == "parameter"})
    return kept[1]


def _start(variable: ModelVariable) -> Any:
    value = variable.start
    if variable.type == "Real":
        return float(value)
    if variable.type == "Integer":
        return int(value)
    if variable.type == "Boolean":
        return value in (True, "true", "1", 1)
    return value
