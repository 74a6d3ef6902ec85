"""FMI 3.0 native FMUs in a C host (tests/hosts/fmi3_host.c). Co-simulation in its three ways of stepping:
without event mode ("plain"), with event mode and early return ("early": fmi3DoStep is looped to the
communication point, each early return handled in event mode and continued from lastSuccessfulTime), and with
event mode without early return ("end": the events are handled at the step's end), communication steps of
10 Ts = 1e-3 s; and model exchange, integrated by the host as fmi2_host.c does (RK4, events by bisection).

1. FMU states round-trip bit for bit in every mode: at a mid-run communication point the host takes
   fmi3GetFMUState and its serialisation, runs to the end, restores the state (fmi3SetFMUState; and
   fmi3DeserializeFMUState into a fresh instance) and runs the same rest again: the outputs, reset_count and the
   events it handles (their times printed with %a) are the same bits.
2. Real-time safe: no heap allocation inside fmi3DoStep, the getters and setters, fmi3EnterEventMode,
   fmi3UpdateDiscreteStates and fmi3EnterStepMode, logging off or on; the same counter counts the state copies
   of fmi3GetFMUState and fmi3DeserializeFMUState, so it is on.
3. The early returns are where they belong: CgLp with fixed reset instants off the sample grid (reset_period
   3.7 Ts, reset_phase 0.3 Ts) returns early at each t_j = reset_phase + j reset_period (<= 1e-9 s), and
   otherwise only at the sample instants k Ts; at every communication point reset_count is the number of t_j
   before it, in every mode.
4. Without event mode the outputs are the FMI 2.0 native FMUs' in fmi2_host.c, bit for bit (same job, h = Ts).
5. The x86_64-windows DLLs under wine, through the same host source cross-compiled, round-trip alike and give
   the x86_64-linux binaries' numbers: the same event times, the same bits but for Reference's C-library sine
   (1 ulp; wine: no counter, a DLL's C library cannot be interposed).
6. Model exchange: the state round trip is bit for bit and the calls of the loop (fmi3SetTime,
   fmi3SetContinuousStates, fmi3GetContinuousStateDerivatives, fmi3GetEventIndicators,
   fmi3CompletedIntegratorStep, fmi3EnterEventMode, fmi3UpdateDiscreteStates, fmi3EnterContinuousTimeMode,
   fmi3GetContinuousStates, the getters and setters) allocate nothing; every row is the FMI 2.0 FMU's in
   fmi2_host.c, to the bit; CgLp's reset_count is the number of sign changes of its input samples, or of its
   fixed reset instants (time events) before each grid point; the DLLs under wine as in 5.
7. components/packaging/fmu_check.py knows FMI 3.0's platform folders: a modelIdentifier that names no library in
   binaries/x86_64-linux/ is found.
"""
import functools
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import c_host
from c_host import inputs_of, run_ok
from components.packaging.fmu_check import check_fmu_file
from helpers import MODELS

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="Linux host (dlopen, malloc interposed; wine)")

MODES = ("plain", "early", "end")
TS = 1e-4                    # [s] the blocks' sample period
H = 10 * TS                  # [s] communication step
STEPS = 25                   # 25 ms: 68 fixed reset instants, none on a communication point
SNAPSHOT = 12                # the communication point of the round trip
PERIOD, PHASE = 3.7 * TS, 0.3 * TS     # [s] CgLp's fixed reset instants: reset_period, reset_phase
SOURCE = c_host.HOSTS / "fmi3_host.c"
LINUX, WINDOWS = "x86_64-linux", "x86_64-windows"


@pytest.fixture(scope="module")
def unzipped3(native3_fmus, tmp_path_factory):
    """model -> c_host.Unzipped of the FMI 3.0 native FMU."""
    return c_host.unzip_all(native3_fmus, tmp_path_factory, "fmi3", MODELS)


@pytest.fixture(scope="module")
def host3(tmp_path_factory):
    return c_host.build_host(tmp_path_factory.mktemp("host3"), source=SOURCE)


@pytest.fixture(scope="module")
def windows_host3(tmp_path_factory):
    return c_host.build_host(tmp_path_factory.mktemp("winhost3"), windows=True, source=SOURCE)


def parameters(fmu):
    """(value reference, value) of the parameters a job sets: CgLp's fixed reset instants."""
    return [(fmu.vrs["reset_period"], PERIOD), (fmu.vrs["reset_phase"], PHASE)] if fmu.model == "CgLp" else []


def job(fmu, folder, platform=LINUX, step=H, steps=STEPS, snapshot=SNAPSHOT, logging=False, fixed=True, **keys):
    """A job of ``fmu`` (c_host.Unzipped, FMI 2.0 or 3.0) on ``platform``: every Float64 input from
    c_host.inputs_of, every Float64, Int32 and (FMI 3.0 co-simulation) Boolean variable of interest read,
    CgLp's fixed reset instants set if ``fixed``; ``keys``: more job keys (modes; interface, states...)."""
    resources = fmu.folder / "resources"
    if platform == WINDOWS:
        library, resources = c_host.wine_path(fmu.binary(platform)), c_host.wine_path(resources) + "\\"
    elif platform == LINUX:
        library, resources = fmu.binary(platform), f"{resources}/"           # FMI 3.0: a path
    else:
        library, resources = fmu.binary(platform), resources.as_uri()        # FMI 2.0: a URI
    variables = fmu.md.modelVariables
    integers = [v.valueReference for v in variables if v.causality == "output" and v.type in ("Integer", "Int32")]
    name = "-".join(map(str, (fmu.model, platform, step, steps, int(logging), int(fixed), *keys.values()))) + ".job"
    if fmu.md.fmiVersion.startswith("3") and keys.get("interface", "cs") == "cs":
        keys["booleans"] = [v.valueReference for v in variables if v.type == "Boolean"]
    return c_host.write_job(Path(folder) / name.replace(" ", ""), library, resources, fmu.guid,
                            [fmu.vrs[n] for n in fmu.inputs], [fmu.vrs[n] for n in fmu.outputs],
                            inputs_of(fmu, steps, step), steps=steps, step=step, logging=logging, snapshot=snapshot,
                            integers=integers, parameters=parameters(fmu) if fixed else (), **keys)


def lines(stdout, tag):
    """{(mode, pass): [(K, rest of the line), ...]} of the host's lines "TAG MODE P R K ..."."""
    found = {}
    for line in stdout.splitlines():
        if line.startswith(tag + " "):
            _, mode, p, _, k, rest = line.split(" ", 5)
            found.setdefault((mode, int(p)), []).append((int(k), rest))
    return found


def values(rest):
    """The numbers of a line: %a as float, %d as int."""
    return [float.fromhex(v) if "x" in v else int(v) for v in rest.split()]


def event_times(stdout, mode, early):
    """The times [s] of pass 0's events in ``mode``: early returns (early) or events at a step's end."""
    return np.array([values(rest)[0] for _, rest in lines(stdout, "event").get((mode, 0), [])
                     if values(rest)[1] == int(early)])


@pytest.fixture(scope="module")
def runs(unzipped3, host3, tmp_path_factory):
    """model -> the host's output of the model's job in the three modes, each run once."""
    folder = tmp_path_factory.mktemp("fmi3-jobs")

    @functools.cache
    def get(model):
        return run_ok(host3, job(unzipped3[model], folder, modes=" ".join(MODES)))
    return get


def assert_round_trip(stdout, mode):
    """Pass 1 (fmi3SetFMUState) and pass 2 (fmi3DeserializeFMUState into a fresh instance) print the rows and
    events of pass 0 from the snapshot on, to the bit; the rows of pass 0 (a list)."""
    rows, events = lines(stdout, "cs"), lines(stdout, "event")
    run = rows[mode, 0]
    assert [k for k, _ in run] == list(range(STEPS))
    rest = run[SNAPSHOT:]
    assert rows[mode, 1] == rows[mode, 2] == rest
    rest_events = [e for e in events.get((mode, 0), []) if e[0] >= SNAPSHOT]
    assert events.get((mode, 1), []) == events.get((mode, 2), []) == rest_events
    return run, rest_events


# --- 1. FMU states round-trip bit for bit ----------------------------------------------------------

@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("model", MODELS)
def test_state_round_trip_is_bit_for_bit(runs, unzipped3, model, mode):
    run, rest_events = assert_round_trip(runs(model), mode)
    fmu = unzipped3[model]
    table = np.array([values(rest) for _, rest in run[SNAPSHOT:]], dtype=float)
    names = ["t", *fmu.outputs, *(n for n in ("reset_count",) if n in fmu.vrs)]
    moving = [n for n, column in zip(names[1:], table.T[1:]) if np.ptp(column) > 0]
    print(f"{model} {mode}: rows {SNAPSHOT}..{STEPS - 1} and {len(rest_events)} events bit for bit after "
          f"fmi3SetFMUState and fmi3DeserializeFMUState into a fresh instance; moving: {', '.join(moving)}")
    if fmu.inputs:
        assert set(fmu.outputs) & set(moving)
    if model == "CgLp":
        assert "reset_count" in moving                                  # resets in the restored rest
        assert bool(rest_events) == (mode != "plain")                   # and events to handle with event mode


# --- 2. no allocation in the real-time calls ------------------------------------------------------

def assert_nothing_allocated(stdout):
    counts = c_host.allocations(stdout)
    for mode in MODES:
        assert counts[f"{mode}/0"] == counts[f"{mode}/1"] == counts[f"{mode}/2"] == (0, 0), (mode, counts)
        assert counts[f"{mode}/control"][0] >= 2, (mode, counts)      # one state copy each: the counter counts
    return counts


@pytest.mark.parametrize("model", MODELS)
def test_real_time_calls_allocate_nothing(runs, model):
    counts = assert_nothing_allocated(runs(model))
    print(f"{model}: (allocations, frees) " + "; ".join(
        f"{mode}: run {counts[f'{mode}/0']}, after fmi3SetFMUState {counts[f'{mode}/1']}, deserialised "
        f"{counts[f'{mode}/2']}, control {counts[f'{mode}/control']}" for mode in MODES))


def test_real_time_calls_allocate_nothing_with_logging_on(unzipped3, host3, tmp_path):
    """CgLp logs its early returns when logging is on; formatting the messages allocates nothing either (the
    host's logger, which prints, is not counted)."""
    stdout = run_ok(host3, job(unzipped3["CgLp"], tmp_path, logging=True, modes=" ".join(MODES)))
    logged = stdout.count("\nLOG ")
    assert stdout.count("early return at t") >= len(event_times(stdout, "early", True)) > 0
    counts = assert_nothing_allocated(stdout)
    print(f"CgLp, logging on: {logged} messages; (allocations, frees) {counts}")


# --- 3. the early returns are at the events ------------------------------------------------------

def fixed_instants(stop):
    """t_j = reset_phase + j reset_period < stop [s]: the rule of the parameters' descriptions."""
    return PHASE + PERIOD * np.arange(math.ceil((stop - PHASE) / PERIOD))


def test_cglp_returns_early_at_each_fixed_reset_instant(runs):
    stdout = runs("CgLp")
    instants, early = fixed_instants(STEPS * H), event_times(stdout, "early", True)
    assert len(instants) == 68 and not np.any(np.abs(instants / H - np.round(instants / H)) < 1e-6)
    distance = np.min(np.abs(early[:, None] - instants[None, :]), axis=0)
    assert distance.max() <= 1e-9, instants[distance > 1e-9]
    samples = np.abs(early / TS - np.round(early / TS)) < 1e-6
    at_instant = np.min(np.abs(early[:, None] - instants[None, :]), axis=1) <= 1e-9
    assert np.all(samples | at_instant)                              # no early return elsewhere
    print(f"CgLp early: {len(early)} early returns, at each of the {len(instants)} fixed instants "
          f"(max distance {distance.max():.2g} s) and {np.sum(samples & ~at_instant)} sample instants")
    ends = event_times(stdout, "end", False)
    assert len(event_times(stdout, "end", True)) == 0
    np.testing.assert_allclose(ends, H * np.arange(1, STEPS + 1), rtol=0, atol=1e-15)


@pytest.mark.parametrize("mode", MODES)
def test_cglp_reset_count_at_each_communication_point_counts_the_instants_before_it(runs, mode):
    rows = lines(runs("CgLp"), "cs")[mode, 0]
    t = np.array([values(rest)[0] for _, rest in rows])
    reset_count = np.array([values(rest)[-2] for _, rest in rows])       # then external_reset, a Boolean
    expected = np.array([np.sum(fixed_instants(STEPS * H) <= time) for time in t])
    assert np.array_equal(reset_count, expected), (reset_count, expected)
    assert reset_count[-1] == 65


# --- 4. without event mode: the FMI 2.0 FMUs' outputs ---------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_plain_mode_gives_the_fmi2_host_outputs_bit_for_bit(unzipped, linux_host, unzipped3, host3, tmp_path, model):
    """Steps of Ts, the same inputs and parameters; the FMI 2.0 host prints %.17g, which is every bit."""
    steps = STEPS * 10
    fmi2 = c_host.outputs(run_ok(linux_host, job(unzipped[model], tmp_path, "linux64", TS, steps)))
    stdout = run_ok(host3, job(unzipped3[model], tmp_path, LINUX, TS, steps, modes="plain"))
    fmi3 = np.array([values(rest)[1:1 + len(unzipped3[model].outputs)] for _, rest in lines(stdout, "cs")["plain", 0]])
    assert fmi2.shape == fmi3.shape == (steps, len(unzipped[model].outputs))
    assert fmi2.tobytes() == fmi3.tobytes()
    print(f"{model}: {steps} steps of Ts, {fmi3.shape[1]} outputs: FMI 3.0 without event mode = FMI 2.0, bit for bit")


# --- 5. the x86_64-windows DLLs under wine ---------------------------------------------------------

WINE_DIFFERENCE = 1e-15
"""max |wine - linux| / max |linux| of a value: Reference's sine is the C library's (glibc's on Linux, msvcrt's
under wine), which may differ in the last bit; the other models and every event time are the same bits."""


@pytest.fixture(scope="module")
def warm_wine(wine, tmp_path_factory):
    """run(host, job) -> the output of ``host job`` under conftest's wine (its wineserver kept running across the
    session). The output goes through files: wine's background processes, which live as long as the wineserver,
    would hold pipes open."""
    command, env = wine
    folder = tmp_path_factory.mktemp("wine-output")

    def run(host, job):
        out, err = folder / f"{job.name}.out", folder / f"{job.name}.err"
        with open(out, "w") as stdout, open(err, "w") as stderr:
            proc = subprocess.run([*command, str(host), str(job)], env=env, stdout=stdout, stderr=stderr, timeout=300)
        text = out.read_text()
        assert proc.returncode == 0, (proc.returncode, text[-3000:], err.read_text()[-3000:])
        assert text.rstrip().endswith("done")
        return text
    return run


def compared(same, wine_values, linux_values):
    """"bit for bit" (``same``: the printed rows are equal), or the max |wine - linux| / max |linux| over the
    columns of the value arrays (rows x values), which must be within WINE_DIFFERENCE."""
    assert wine_values.shape == linux_values.shape
    scale = np.maximum(np.abs(linux_values).max(axis=0), 1e-300)
    difference = (np.abs(wine_values - linux_values) / scale).max()
    assert difference <= WINE_DIFFERENCE, difference
    return "bit for bit" if same else f"max relative difference {difference:.2g}"


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_windows_dll_under_wine(warm_wine, windows_host3, runs, unzipped3, tmp_path, model):
    fmu = unzipped3[model]
    assert fmu.binary(WINDOWS).is_file(), f"no binaries/{WINDOWS}/{model}.dll in the FMU"
    stdout = warm_wine(windows_host3, job(fmu, tmp_path, WINDOWS, modes=" ".join(MODES)))
    assert c_host.allocations(stdout) is None                         # no counter on Windows
    linux = runs(model)
    report = []
    for mode in MODES:
        rows, events = assert_round_trip(stdout, mode)
        linux_rows, linux_events = assert_round_trip(linux, mode)
        assert events == linux_events, mode
        table = [np.array([values(rest) for _, rest in r], dtype=float) for r in (rows, linux_rows)]
        report.append(f"{mode}: " + compared(rows == linux_rows, *table))
    print(f"{model} wine {WINDOWS} vs {LINUX}: " + "; ".join(report))


# --- 6. model exchange ---------------------------------------------------------------------------

ME_CASES = [(m, "") for m in MODELS] + [("CgLp", "interpolated"), ("CgLp", "fixed instants")]
ME_IDS = [f"{m} {case}".strip() for m, case in ME_CASES]


def me_job(fmu, folder, case, platform=LINUX):
    """test_c_host_me's Model Exchange job of ``fmu`` (FMI 2.0 or 3.0): its steps, snapshot and inputs; CgLp's
    inputs interpolated, or its fixed reset instants set (time events)."""
    return job(fmu, folder, platform, c_host.H, c_host.STEPS, c_host.SNAPSHOT,
               fixed=case == "fixed instants", interface="me", states=fmu.md.numberOfContinuousStates,
               indicators=fmu.md.numberOfEventIndicators, interpolate=int(case == "interpolated"))


@pytest.fixture(scope="module")
def me_runs(unzipped3, host3, tmp_path_factory):
    """(model, case) -> the host's output of the FMI 3.0 ME job, each run once."""
    folder = tmp_path_factory.mktemp("fmi3-me-jobs")

    @functools.cache
    def get(model, case):
        return run_ok(host3, me_job(unzipped3[model], folder, case))
    return get


@pytest.mark.parametrize("model, case", ME_CASES, ids=ME_IDS)
def test_me_round_trips_bit_for_bit_and_allocates_nothing(me_runs, model, case):
    stdout = me_runs(model, case)
    run, restored, deserialized = (c_host.text_rows(stdout, p) for p in (0, 1, 2))
    rest = range(c_host.SNAPSHOT, c_host.STEPS)
    assert sorted(run) == list(range(c_host.STEPS)) and sorted(restored) == sorted(deserialized) == list(rest)
    assert all(restored[k] == deserialized[k] == run[k] for k in rest)
    counts = c_host.allocations(stdout)
    print(f"{model} {case}".strip() + f": rows {rest.start}..{rest.stop - 1} bit for bit after fmi3SetFMUState and "
          f"fmi3DeserializeFMUState; (allocations, frees) {counts}")
    assert counts["0"] == counts["1"] == counts["2"] == (0, 0) and counts["control"][0] >= 2


@pytest.mark.parametrize("model, case", ME_CASES, ids=ME_IDS)
def test_me_gives_the_fmi2_host_rows_bit_for_bit(me_runs, unzipped, linux_host, tmp_path, model, case):
    """The same integrator in fmi2_host.c on the FMI 2.0 FMU: every row of every pass (t, outputs, reset_count,
    states, derivatives, indicators, as %a) is the same text."""
    fmi2 = run_ok(linux_host, me_job(unzipped[model], tmp_path, case, "linux64"))
    fmi3 = me_runs(model, case)
    assert [line for line in fmi2.splitlines() if line.startswith("me ")] == \
        [line for line in fmi3.splitlines() if line.startswith("me ")]


@pytest.mark.parametrize("case", ["", "interpolated", "fixed instants"])
def test_me_cglp_reset_count(me_runs, unzipped3, case):
    """At every grid point: the sign changes of the input samples (zero-crossing trigger), or the fixed instants
    before it."""
    fmu = unzipped3["CgLp"]
    rows = c_host.me_rows(me_runs("CgLp", case))[0]
    column = 1 + len(fmu.outputs)                                    # t, the Float64 outputs, reset_count
    t = np.array([rows[k][0] for k in sorted(rows)])
    reset_count = np.array([rows[k][column] for k in sorted(rows)])
    if case == "fixed instants":
        expected = np.array([np.sum(fixed_instants(t[-1] + TS) <= time + 1e-12) for time in t])
    else:
        expected = c_host.sign_changes(inputs_of(fmu)[:len(t), fmu.inputs.index("u")])
    print(f"CgLp model exchange {case or 'zero crossings'}: reset_count {reset_count[-1]:.0f}, expected {expected[-1]}")
    assert np.array_equal(reset_count, expected) and expected[-1] > 0


@pytest.mark.slow
@pytest.mark.parametrize("model, case", ME_CASES, ids=ME_IDS)
def test_me_windows_dll_under_wine(warm_wine, windows_host3, me_runs, unzipped3, tmp_path, model, case):
    stdout = warm_wine(windows_host3, me_job(unzipped3[model], tmp_path, case, WINDOWS))
    assert c_host.allocations(stdout) is None                         # no counter on Windows
    windows, restored, deserialized = (c_host.text_rows(stdout, p) for p in (0, 1, 2))
    assert all(restored[k] == deserialized[k] == windows[k] for k in restored)
    assert sorted(restored) == list(range(c_host.SNAPSHOT, c_host.STEPS))
    linux = me_runs(model, case)
    table = [c_host.me_rows(out)[0] for out in (stdout, linux)]
    print(f"{model} {case}".strip() + f" model exchange, wine {WINDOWS} vs {LINUX}: " + compared(
        windows == c_host.text_rows(linux, 0),
        *(np.array([rows[k] for k in range(c_host.STEPS)]) for rows in table)))


# --- 7. fmu_check knows the FMI 3.0 platform folders ----------------------------------------------

def test_fmu_check_finds_a_missing_library_in_an_fmi3_platform_folder(native3_fmus, tmp_path):
    assert check_fmu_file(native3_fmus["CgLp"]) is None
    damaged = tmp_path / "CgLp.fmu"
    with zipfile.ZipFile(native3_fmus["CgLp"]) as source, zipfile.ZipFile(damaged, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'modelIdentifier="CgLp"', b'modelIdentifier="CgLpX"')
            target.writestr(item, data)
    problem = check_fmu_file(damaged)
    assert problem == ("CoSimulation modelIdentifier 'CgLpX' names no binary: binaries/x86_64-linux/ has CgLp.so, "
                       "not CgLpX.so"), problem
