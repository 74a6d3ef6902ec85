"""The rdob command line: build and inspect the FMUs, run the paper's set-ups."""
from __future__ import annotations

import argparse
import os
import sys
from contextlib import contextmanager
from dataclasses import replace
from typing import TYPE_CHECKING, NoReturn

from .cosim.executor import CHOICES as EXECUTORS
from .defaults import DEFAULTS, KIND, KINDS
from .observer.outcome import CRITERIA, STATUSES
from .topologies import DOB_INPUTS, MAIN_JOB, choices

if TYPE_CHECKING:
    from collections.abc import Iterator, Sequence

    from .experiment import Experiment, RunResult


class CliError(Exception):
    """A one-line message for the user; exit code 2."""


@contextmanager
def _one_line(*errors: type[BaseException], path: str = "") -> Iterator[None]:
    """``errors`` as a CliError of their message; an OSError (e.g. a folder that cannot be written, a
    full disk) as one of its file (``path`` when it names none) and its reason."""
    try:
        yield
    except errors as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"{exc.filename or path}: {exc.strerror or exc}") from None


def _build(args: argparse.Namespace) -> int:
    from components.packaging.native_build import NativeBuildError
    from components.packaging.pythonfmu_build import BuildError
    if args.fmi_version == 3 and not args.native:
        raise CliError("--fmi-version 3: only the native FMUs are built as FMI 3.0, not --kind pythonfmu "
                       "(add --native or leave out --kind)")
    if args.fmi_version == 3 and args.cross_check:
        raise CliError("--fmi-version 3: the FMI Cross-Check files are written for FMI 2.0 FMUs only")
    args.out = args.out or (("fmus/native3" if args.fmi_version == 3 else "fmus/native") if args.native else "fmus")
    with _one_line(BuildError, NativeBuildError, path=args.out):    # the compiler's output, in one message
        return _build_kind(args)


def _build_kind(args: argparse.Namespace) -> int:
    out = args.out
    if args.native:
        from components.packaging.native_build import build_native
        from components.packaging.toolchains import install_hint, missing_platforms
        missing = missing_platforms()
        if missing and args.require_platforms:
            raise CliError(f"--require-platforms: no C compiler for {', '.join(missing)} ({install_hint()})")
        _notice_missing("rdob build", "the native FMUs carry", missing)
        paths = build_native(out, fmi_version=args.fmi_version)
    else:
        from components.packaging.pythonfmu_build import build_all
        paths = build_all(out)
    for path in paths:
        print(f"built {path}")
    from .cosim.executor import compile_executor
    library = compile_executor()
    print(f"rdob build: step executor in {library}" if library else
          "rdob build: no C compiler, `rdob run` uses the Python loop", file=sys.stderr)
    if args.cross_check:                 # simulates each FMU with fmpy: orchestrator side
        from .export.crosscheck import write_all
        write_all(paths, args.out)
        print(f"FMI cross-check files in {args.out}/cross-check/ (fmus/2.0/cs/linux64/...)")
    return 0


def _info(args: argparse.Namespace) -> int:
    from .cosim.info import FMUFileError, describe, listing
    if not args.fmu:
        if not os.path.isdir(args.fmu_dir):
            raise CliError(f"no folder {args.fmu_dir}/: rdob build writes the FMUs there (or name an FMU: "
                           "rdob info FILE.fmu)")
        rows = listing(args.fmu_dir)
        if not rows:
            raise CliError(f"no FMU under {args.fmu_dir}/: rdob build writes them (or name an FMU: "
                           "rdob info FILE.fmu)")
        print(f"FMUs under {args.fmu_dir}/ (path, kind, FMI version, interfaces, platforms):")
        print("\n".join(f"  {row}" for row in rows))
        print(f"rdob info FILE.fmu shows one's inputs, outputs and parameters, e.g. rdob info "
              f"{rows[0].split('  ')[0]}")
        return 0
    status = 0
    for path in args.fmu:
        try:
            print(describe(path))
        except FMUFileError as exc:
            print(f"rdob info: {exc}", file=sys.stderr)
            status = 2
    return status


def _run(args: argparse.Namespace) -> int:
    from .cosim import interrupt
    restore = interrupt.install()            # SIGINT/SIGTERM end the run at its next chunk, never in FMU code
    from components.packaging.native_build import NativeBuildError

    from .cosim import scratch
    from .cosim.executor import ExecutorUnavailable
    from .cosim.fmu import FMUError
    from .cosim.info import FMUFileError
    from .cosim.master import AlgebraicLoop
    from .cosim.plan import EventLoopUnsettled
    from .experiment import Experiment, Kind, Master, Recording, ReferenceSignal, described_name, run
    from .observer import output
    from .progress import RunProgress
    names = MAIN_JOB if args.topology == "all" else (args.topology,)
    rows = []
    try:
        with _one_line(ValueError, FMUError, FMUFileError, AlgebraicLoop, EventLoopUnsettled, NativeBuildError,
                       ExecutorUnavailable, output.OutputBusy):
            if args.topology == "all":
                _check_main_job_overrides(args.set or {})
                if args.name:
                    raise ValueError(f"--name {args.name}: names one run, and the main job has "
                                     f"{len(MAIN_JOB)}; choose it with --topology")
            scratch.per_process_root()       # FMU extraction folders: removed at exit, on signals, after a kill
            with output.folder(args.out):    # one job, one lock: a second run on this --out fails at once
                for name in names:
                    if interrupt.received():
                        break
                    experiment = Experiment(
                        name, dob_input=args.dob_input, overrides=args.set, stop_time=args.stop_time,
                        step=args.step, reference=ReferenceSignal(frequency=args.ref_freq, amplitude=args.ref_amp),
                        noise=args.noise, hysteresis=not args.no_hysteresis, seed=args.seed, bound=args.bound,
                        master=Master(mode=args.master, executor=args.executor),
                        kind=Kind(native=args.native, interface=args.interface, rtol=args.rtol, atol=args.atol),
                        recording=Recording(out=args.out, every=args.record_every, columns=args.record,
                                            data_format=args.format),
                        fmu_dir=args.fmu_dir)
                    experiment = replace(experiment, name=args.name or described_name(experiment))
                    progress = RunProgress(experiment.setup.label, experiment.step)
                    try:
                        drawn = progress.draws(experiment.steps + 1)
                        rows.append(run(experiment, progress=progress if drawn else None))
                    except FMUError as exc:
                        raise FMUError(_traced(exc, experiment)) from None
                    finally:
                        progress.close()
    finally:
        restore()
    _table(rows)
    for r in rows:
        s = r.status
        if s["status"] == "diverged":
            print(f"{r.topology}: diverged at t = {s['time']:.4f} s: {s['signal']} = {s['value']:.4g} "
                  f"(bound {s['bound']:g} V); results kept up to then")
    short = {}
    for r in rows:
        if r.status.get("too_short"):
            short.setdefault(r.status["too_short"], []).append(r.topology)
    for reason, names in short.items():
        print(f"{', '.join(names)}: too-short: {reason}")
    if rows:
        print(f"results in {args.out}/<run>.{args.format}, .json and .cpsd.csv")
    stopped = interrupt.received()
    if stopped:
        kept = [f"{r.topology} ({r.status['steps']} steps)" for r in rows if r.status["status"] == "interrupted"]
        print(f"rdob run: interrupted by {stopped}" + (f"; partial results kept: {', '.join(kept)}" if kept else ""),
              file=sys.stderr)
        return interrupt.EXIT_CODES.get(stopped, 130)
    failing = [r.topology for r in rows if r.status["status"] in args.fail_on]
    if failing:
        print(f"rdob run: --fail-on {','.join(sorted(args.fail_on))}: {', '.join(failing)}", file=sys.stderr)
    return 1 if failing else 0


def _traced(error: Exception, experiment: Experiment) -> str:
    """An FMU's refusal of a non-finite value, with the run's settings that differ from its topology's
    (the likely cause: the paper's set-ups stay finite)."""
    from .experiment import differences
    changed = differences(experiment)
    if "not finite" not in str(error) or not changed:
        return str(error)
    return f"{error}; this run's settings beyond {experiment.topology}'s: {', '.join(changed)}"


def _check_main_job_overrides(overrides: dict[str, dict[str, object]]) -> None:
    """--set without --topology applies to every run of the main job, so each needs the instance."""
    from .experiment import resolve
    for instance, params in overrides.items():
        lacking = [n for n in MAIN_JOB if instance not in resolve(n)[0].blocks]
        if not lacking:
            continue
        having = [n for n in choices() if instance in resolve(n)[0].blocks]
        setting = f"--set {instance}.{next(iter(params))}"
        if not having:
            raise ValueError(f"{setting}: no topology has an instance '{instance}'")
        raise ValueError(f"{setting}: the main job runs {', '.join(MAIN_JOB)}, and {', '.join(lacking)} "
                         f"{'has' if len(lacking) == 1 else 'have'} no instance '{instance}'; choose a run "
                         f"with --topology (with '{instance}': {', '.join(having)})")


def _sweep(args: argparse.Namespace) -> int:
    from components.packaging.native_build import NativeBuildError

    from .cosim.info import FMUFileError
    from .sweep.runner import SpecError, sweep
    with _one_line(SpecError, NativeBuildError, FMUFileError):
        return sweep(args.spec, args.out, scheduler=args.scheduler, workers=args.workers,
                     fmu_dir=args.fmu_dir, metric=args.metric, native=args.native)


def _report(args: argparse.Namespace) -> int:
    from .progress import Stages
    from .report import build
    progress = Stages("report")
    try:
        summary = build(args.out, fmu_dir=args.fmu_dir, progress=progress, native=args.native)
    except (ValueError, OSError) as exc:
        raise CliError(str(exc)) from None
    finally:
        progress.close()
    print(f"report written to {args.out}/README.md, {args.out}/summary.json and its figures "
          f"({summary['report_seconds']:.0f} s)")
    return 0


def _export_ssp(args: argparse.Namespace) -> int:
    from components.packaging.native_build import NativeBuildError

    from .cosim.fmu import FMUError
    from .cosim.info import FMUFileError
    from .experiment import Experiment, Kind
    from .export.ssp import export_ssp
    out = args.out or f"{args.topology}.ssp"
    with _one_line(ValueError, FMUError, FMUFileError, NativeBuildError):
        experiment = Experiment(args.topology, dob_input=args.dob_input, overrides=args.set,
                                stop_time=args.stop_time, kind=Kind(native=args.native), fmu_dir=args.fmu_dir)
        path = export_ssp(experiment, out)
    print(f"wrote {path}")
    return 0


def _notice_missing(command: str, what: str, missing: list[str]) -> None:
    """One line on stderr per platform no installed compiler builds: a notice, not an error."""
    from components.packaging.toolchains import install_hint
    for name in missing:
        print(f"{command}: no C compiler for {name}: {what} no {name} binary ({install_hint()})", file=sys.stderr)


def _export_fmu(args: argparse.Namespace) -> int:
    from components.packaging.native_build import NativeBuildError

    from .cosim.fmu import FMUError
    from .cosim.info import FMUFileError
    from .experiment import Experiment, Kind
    from .cosim.master import AlgebraicLoop
    from .export.loop_fmu import LoopFMUError, export_fmu, this_platform
    folder = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        raise CliError(f"{args.out}: cannot write there ({folder} is not a writable folder)")
    if os.path.isdir(args.out):
        raise CliError(f"{args.out}: is a folder (give the FMU's file name)")
    with _one_line(ValueError, FMUError, FMUFileError, NativeBuildError, LoopFMUError, AlgebraicLoop, path=args.out):
        experiment = Experiment(args.topology, dob_input=args.dob_input, overrides=args.set,
                                stop_time=args.stop_time, kind=Kind(native=True), fmu_dir=args.fmu_dir)
        path = export_fmu(experiment, args.out, controller=args.controller, fmi_version=args.fmi_version,
                          with_reference=args.with_reference,
                          platforms=[this_platform()] if args.this_platform else None)
    if not args.this_platform:
        from components.packaging.toolchains import missing_platforms
        _notice_missing("rdob export-fmu", "the FMU carries", missing_platforms())
    print(f"wrote {path}")
    return 0


def _export_fmu_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-fmu", help="write a topology as one self-contained FMI Co-Simulation FMU "
                                          "(the whole loop, or with --controller all but the plant)",
                       description="Write the loop of `rdob run --native` as one FMU, its component models "
                                   "compiled in: the same stages in the same order, so its outputs are the "
                                   "run's bits. Whole loop: no inputs, the run's columns as outputs. "
                                   "--controller: inputs r and y (sensor voltage; with --dob-input clipped "
                                   "also u_amp), outputs u_p, e, d_hat, reset_count; with --with-reference "
                                   "it computes r itself. "
                                   "Parameters: every instance parameter, named INST.PAR as "
                                   "--set names them, with this topology's values. Communication step: "
                                   "Ts = 1e-4 s or any other, sampled at Ts and held between samples.")
    p.add_argument("--topology", required=True, choices=choices())
    p.add_argument("--out", required=True, metavar="PATH.fmu", help="the FMU file to write")
    p.add_argument("--controller", action="store_true", help="everything but the plant (inputs r and y)")
    p.add_argument("--with-reference", action="store_true",
                   help="with --controller: the reference inside the controller FMU (parameters reference.*), "
                        "input y only")
    p.add_argument("--fmi-version", type=int, default=2, choices=(2, 3),
                   help="FMI version: 2 (default) or 3, both Co-Simulation")
    p.add_argument("--this-platform", action="store_true",
                   help="a binary for this machine only (default: for every platform a compiler is installed for, "
                        "as the component FMUs)")
    p.add_argument("--stop-time", type=float, default=DEFAULTS["stop_time"], metavar="S",
                   help="the FMU's default experiment stop time [s]")
    _set_option(p, ": its default in the FMU")
    _dob_input_option(p)
    _fmu_dir_option(p, " (the native ones, in <fmu-dir>/native)")
    p.set_defaults(func=_export_fmu)


def _host_env(args: argparse.Namespace) -> int:
    from .export.hostenv import HostEnvError, format_env, host_env
    try:
        print(format_env(host_env(), args.format))
    except HostEnvError as exc:
        raise CliError(str(exc)) from None
    return 0


def _table(results: Sequence[RunResult]) -> None:
    """Every metric of every run that has a column (orchestrator.observer.metrics), whatever its status;
    wall time and RTF last."""
    from .observer.metrics import cell as metric_cell, table
    columns = table()
    head = ("topology", "status") + tuple(h for h, _, _ in columns) + ("wall [s]", "RTF")
    lines = [head]
    for r in results:
        m, s = r.metrics, r.status
        lines.append((r.topology, s["status"]) + tuple(metric_cell(m.get(k), f) for _, k, f in columns)
                     + (f"{s['wall_time']:.2f}", f"{s['real_time_factor']:.2f}"))
    widths = [max(len(row[i]) for row in lines) for i in range(len(head))]
    for row in lines:
        print("  ".join(cell.rjust(w) if i else cell.ljust(w) for i, (cell, w) in enumerate(zip(row, widths))))


def _statuses(text: str) -> set[str]:
    """--fail-on: comma-separated statuses."""
    chosen = {t.strip() for t in text.split(",") if t.strip()}
    unknown = chosen - set(STATUSES)
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown status {', '.join(sorted(unknown))} "
                                         f"(statuses: {', '.join(STATUSES)})")
    return chosen


def _assignment(text: str) -> tuple[str, str, bool | int | float]:
    """instance.parameter=value -> (instance, parameter, value)."""
    try:
        target, value = text.split("=", 1)
        instance, parameter = target.split(".", 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not instance.parameter=value") from None
    lowered = value.strip().lower()
    if lowered in ("true", "false"):
        return instance, parameter, lowered == "true"
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{value}' in '{text}' is not a number") from None
    integral = number.is_integer() and "." not in value and "e" not in lowered
    return instance, parameter, int(number) if integral else number


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage itself is in --help)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _dob_input_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dob-input", default=DOB_INPUTS[0], choices=DOB_INPUTS,
                   help="what the DOB takes besides y: the commanded u_p (the paper's) or the amplifier's "
                        "output plant.u_amp, clipped at +-u_max (a run so changed is named <topology>-clipped; "
                        "topologies without a DOB are unchanged; default %(default)s)")


def _set_option(p: argparse.ArgumentParser, example: str = "") -> None:
    p.add_argument("--set", type=_assignment, action="append", default=[], metavar="INST.PAR=VALUE",
                   help=f"override an instance parameter{example} (repeatable)")


def _fmu_dir_option(p: argparse.ArgumentParser, note: str = "") -> None:
    p.add_argument("--fmu-dir", default="fmus", help=f"where the FMUs are (built if missing){note}")


def _kind_option(p: argparse.ArgumentParser, where: str = "in <fmu-dir>/native, built when missing or out of date",
                 python_where: str = "in <fmu-dir>") -> None:
    p.add_argument("--kind", choices=KINDS, default=KIND,
                   help=f"which FMUs: native, the self-contained C ones {where}; or pythonfmu, the ones "
                        f"{python_where} that run Python code (default %(default)s)")
    p.add_argument("--native", dest="kind", action="store_const", const="native", help="the same as --kind native")


def _parser() -> _Parser:
    parser = _Parser(prog="rdob", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("build", help="build all component FMUs")
    p.add_argument("--out", default=None, help="output folder (default: fmus/native/, fmus/native3/ with "
                                               "--fmi-version 3, fmus/ with --kind pythonfmu)")
    _kind_option(p, "compiled from C, needing no Python in the importer, for Linux, Windows and macOS on x86-64 "
                    "and aarch64 (FMI 2.0: linux64, win64, darwin64)", "for Python hosts")
    p.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                   help="native only: 3 writes FMI 3.0 FMUs (model exchange and co-simulation with event "
                        "mode) to fmus/native3/ unless --out; default 2")
    p.add_argument("--require-platforms", "--require-win64", action="store_true", dest="require_platforms",
                   help="native only: fail (exit 2) instead of leaving out the binaries of a platform that no "
                        "installed compiler builds")
    p.add_argument("--cross-check", action="store_true",
                   help="also write FMI Cross-Check files per FMU (reference input, reference result "
                        "from fmpy, options, README) under <out>/cross-check/")
    p.set_defaults(func=_build)
    p = sub.add_parser("info", help="print an FMU's inputs, outputs and parameters; without a path, list the FMUs "
                                    "under --fmu-dir")
    p.add_argument("fmu", nargs="*", help="FMU file(s) (none: list the FMUs under --fmu-dir)")
    p.add_argument("--fmu-dir", default="fmus", help="the folder listed when no FMU is named (default fmus)")
    p.set_defaults(func=_info)
    p = sub.add_parser("run", help="co-simulate the paper's set-ups (default: all, 30 Hz reference)",
                       description="Co-simulate and label each run by what happened: "
                                   + "; ".join(f"{k}: {v}" for k, v in CRITERIA.items())
                                   + ". Exit status 0 whatever the statuses, unless --fail-on names them.")
    p.add_argument("--topology", default="all", choices=choices() + ("all",),
                   help="'all' runs the four set-ups as published and the RDOBs with partial reset: "
                        + ", ".join(MAIN_JOB))
    p.add_argument("--stop-time", type=float, default=DEFAULTS["stop_time"], metavar="S",
                   help="simulated time [s] (default %(default)g)")
    p.add_argument("--ref-freq", type=float, default=DEFAULTS["ref_freq"], metavar="HZ",
                   help="reference frequency [Hz] (default %(default)g)")
    p.add_argument("--ref-amp", type=float, default=DEFAULTS["ref_amp"], metavar="V",
                   help="reference amplitude [sensor V] (default %(default)g V = 1 um)")
    p.add_argument("--noise", type=float, default=DEFAULTS["noise"], metavar="STD",
                   help="sensor noise std [V] (default %(default)g V = 0.5 nm)")
    p.add_argument("--no-hysteresis", action="store_true", help="linear plant (Bouc-Wen off)")
    _dob_input_option(p)
    p.add_argument("--seed", type=int, default=DEFAULTS["seed"], help="sensor noise seed (default %(default)d)")
    p.add_argument("--master", default=DEFAULTS["master"], choices=("gauss-seidel", "jacobi"))
    p.add_argument("--step", type=float, default=DEFAULTS["step"], metavar="S",
                   help="communication step [s], a multiple of Ts = 1e-4 (default %(default)g)")
    p.add_argument("--bound", type=float, default=DEFAULTS["bound"], metavar="V",
                   help="runaway bound [V] on every signal declared in volts: beyond it the run stops "
                        "as diverged (default %(default)g)")
    p.add_argument("--fail-on", type=_statuses, default=set(), metavar="STATUSES",
                   help="exit 1 if a run ends with one of these statuses, e.g. diverged,growing "
                        f"(statuses: {', '.join(STATUSES)}; default: never)")
    _set_option(p, ", e.g. cglp.gamma=0.5")
    _fmu_dir_option(p)
    _kind_option(p)
    p.add_argument("--executor", default="auto", choices=EXECUTORS,
                   help="step loop: the compiled one (c), the Python one, or auto (c when a C compiler is there)")
    p.add_argument("--interface", default=DEFAULTS["interface"], choices=("cs", "me"),
                   help="cs: co-simulation (default); me: the native FMUs' Model Exchange, integrated "
                        "together by DOP853 (not with --kind pythonfmu)")
    p.add_argument("--rtol", type=float, default=DEFAULTS["rtol"], help="with --interface me: DOP853's relative "
                   "tolerance (default %(default)g)")
    p.add_argument("--atol", type=float, default=DEFAULTS["atol"], help="with --interface me: DOP853's absolute "
                   "tolerance, in the states' units (default %(default)g)")
    p.add_argument("--out", default="out",
                   help="folder for <run>.csv (or .parquet), .json and .cpsd.csv, written as one set under a lock "
                        "on the folder (default out/)")
    p.add_argument("--name", default=None,
                   help="the run's name, which names its files (default: the topology's, followed by each "
                        "setting that differs from it, e.g. rdob1+master=jacobi+cglp.gamma=0.5)")
    p.add_argument("--record-every", type=int, default=1, metavar="N",
                   help="keep every N-th step in the data file (default 1: every step); "
                        "the metrics use every step whatever is kept")
    p.add_argument("--record", default=None, metavar="COLUMNS",
                   help="comma-separated columns to keep after time, e.g. y,e,u_p (default: all)")
    p.add_argument("--format", default="csv", choices=("csv", "parquet"),
                   help="data file format; the rows stream to it during the run (default csv)")
    p.set_defaults(func=_run)
    p = sub.add_parser("export-ssp", help="write a topology as an SSP 1.0 archive (Sum FMUs for the junctions)")
    p.add_argument("--topology", required=True, choices=choices())
    p.add_argument("--out", default=None, help="archive path (default <topology>.ssp)")
    p.add_argument("--stop-time", type=float, default=DEFAULTS["stop_time"], metavar="S",
                   help="default experiment stop time [s]")
    _set_option(p)
    _dob_input_option(p)
    _fmu_dir_option(p)
    _kind_option(p)
    p.set_defaults(func=_export_ssp)
    _export_fmu_parser(sub)
    p = sub.add_parser("sweep", help="run every point of a TOML spec (grid, random draws) on Dask; "
                                     "results table, figures; resumable",
                       description="Run the points of SPEC (TOML: topology or topologies, experiment "
                                   "settings as top-level keys, [set] fixed INST.PAR overrides, [grid] "
                                   "lists, [random] n, draw_seed and {low, high, log} ranges, metrics) "
                                   "on a local Dask cluster or on --scheduler. Writes DIR/results.csv, "
                                   "DIR/results.parquet, DIR/sweep.json and a heat map per swept pair; "
                                   "a rerun into the same DIR skips the points already done.")
    p.add_argument("spec", metavar="SPEC.toml", help="the sweep spec")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (resumes what is in it)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="an existing Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster, "
                        "one worker process per core, started and stopped here)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local cluster size (default: one per core; ignored with --scheduler)")
    p.add_argument("--metric", default=None,
                   help="metric of the heat maps: one of the spec's metric columns, wall_time or "
                        "harmonics_nm2.K, the error power at the K-th harmonic of the reference "
                        "(default rms_error_nm, or the spec's first metric when it does not ask for that)")
    _fmu_dir_option(p, "; the client sends them to the workers")
    _kind_option(p, "in <fmu-dir>/native, for the points whose spec does not set native; built when missing "
                    "or out of date")
    p.set_defaults(func=_sweep)
    p = sub.add_parser("report", help="regenerate the paper's analysis and results (figures, summary.json, "
                                      "README.md with the claims table)")
    p.add_argument("--out", default="report", help="output folder (default report/)")
    _fmu_dir_option(p)
    _kind_option(p)
    p.set_defaults(func=_report)
    p = sub.add_parser("host-env", help="print the environment a non-Python FMI host (ecos, cosim, a C "
                                        "program) needs to run the FMUs: libpython preloaded, PYTHONHOME, "
                                        "PYTHONPATH of this interpreter",
                       description="Print, one per line, the variables a host process that is not Python "
                                   "needs for these FMUs: pythonfmu's runtime calls libpython without "
                                   "linking it. Set them for the host only, e.g. "
                                   "(eval \"$(rdob host-env)\"; ecos simulate --path x.ssp --stepSize 1e-4) "
                                   "or env $(rdob host-env --format env) ecos simulate ... (paths without "
                                   "spaces); PYTHONHOME set for a whole shell would break other Pythons.")
    p.add_argument("--format", default="sh", choices=("sh", "env", "cmd"),
                   help="sh: export K='v' (default); env: K=v (env files, env(1)); cmd: set K=v (Windows)")
    p.set_defaults(func=_host_env)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if getattr(args, "set", None) is not None:
            merged = {}
            for instance, parameter, value in args.set:
                merged.setdefault(instance, {})[parameter] = value
            args.set = merged
        if getattr(args, "kind", None) is not None:
            args.native = args.kind == "native"
        return args.func(args)
    except CliError as exc:
        print(f"rdob {args.command}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rdob: interrupted", file=sys.stderr)
        return 130


def entry() -> NoReturn:
    """The ``rdob`` command (and ``python -m orchestrator.cli``): main() in a process of its own."""
    from .cosim import interrupt
    interrupt.started()                     # imports done: a SIGINT is main()'s KeyboardInterrupt from here
    interrupt.keep_installed()              # a SIGINT after the run's last check is noted, not raised
    code = 130
    try:
        code = main()
    except KeyboardInterrupt:               # a second SIGINT between main's return and ignore()
        pass
    except BrokenPipeError:                 # stdout's reader left (rdob info X | head): nothing to say
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # nor at exit's flush
        code = 141                          # 128 + SIGPIPE, as a shell pipeline reports it
    finally:
        interrupt.ignore()                  # results committed and reported: nothing left to interrupt
    sys.exit(code)


if __name__ == "__main__":
    entry()
