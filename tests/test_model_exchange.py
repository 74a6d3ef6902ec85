"""FMI 2.0 Model Exchange of the native FMUs, against independent references.

1. CgLp (the continuous CgLp of eq. Arhocglp, the reset of eq. GReset as a state
   event) driven by u = a sin(w t) equals the exact solution
   x(t) = x_p(t) + e^{A (t - t_k)} (x(t_k+) - x_p(t_k)) with x_R -> gamma x_R at every
   zero crossing t_k = k pi / w (x_p the linear steady state), and counts the crossings.
2. PiezoPlant in ME driven by the same 10 kHz held input as its co-simulation kind
   gives its bits (no continuous state: the held-input closed form between the samples,
   tests/test_plant_me_exact.py); HinfController and LinearFilter, whose samples are
   time events, give the co-simulation bits.
3. FMU states round-trip bit for bit in ME; refused ME calls give one line and leave
   the instance usable.
4. Other people's hosts and tools run all six as ME: fmpy (CVode) in an empty
   environment, Reference-FMUs' fmusim (CVode), the FMU Compliance Checker (-k me and
   -k cs) and OMSimulator (--mode=me); fmpy's validate_fmu reports nothing. CgLp's
   reset_count on a sine equals the number of crossings in fmpy, fmusim and the checker.

The host of 1-3 is tests/me_host.py (fmpy's FMU2Model, scipy's DOP853 at rtol 1e-12).
The tools are looked up in ../shared/tools (RDOB_TOOLS overrides); a missing tool skips.
"""
import csv
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu, validate_model_description

from helpers import MODELS, PLAIN_PATH, SUMMARY, exact_cglp, tool
from me_host import MeHost

TS = 1e-4
AMPLITUDE, FREQUENCY = 1.0, 50.0           # CgLp's sine: crossings every 10 ms
W = 2.0 * math.pi * FREQUENCY
STOP = 0.0555                               # 5 crossings, the stop between two


def sine(t):
    return {"u": AMPLITUDE * math.sin(W * t)}


def sine_and_cosine(t):
    """u a sine, the external trigger's u_reset a cosine of the same frequency: resets at its crossings."""
    return {"u": AMPLITUDE * math.sin(W * t), "u_reset": math.cos(W * t)}


def crossings(stop):
    return int(math.floor(stop * W / math.pi))


# --- 1. CgLp against the exact continuous solution ------------------------------------

DELTA = 0.3
TRIGGERS = {   # name: (parameters, reset instants of a sin(w t) up to STOP)
    "zero crossing, gamma 0": ({"gamma": 0.0}, [k * math.pi / W for k in range(1, 6)]),
    "zero crossing, gamma 0.4": ({"gamma": 0.4}, [k * math.pi / W for k in range(1, 6)]),
    # on entering [-delta, delta]: |sin| falls through delta/a, from the start inside
    "reset band": ({"gamma": 0.4, "reset_band": DELTA},
                   [(k * math.pi - math.asin(DELTA / AMPLITUDE)) / W for k in range(1, 6)]),
    # a crossing less than dwell_time after the last reset does not reset
    "dwell time": ({"gamma": 0.0, "dwell_time": 0.015}, [0.01, 0.03, 0.05]),
    "fixed instants": ({"gamma": 0.4, "reset_period": 0.0073, "reset_phase": 0.002},
                       [0.002 + j * 0.0073 for j in range(8)]),
    # u_reset = cos(w t) watched instead of u: resets at its crossings, u still drives the states
    "external": ({"gamma": 0.4, "external_reset": True}, [(k + 0.5) * math.pi / W for k in range(6)]),
}


def against_exact(path, folder, trigger, **run_options):
    """CgLp ME (the FMU at ``path``) on the sine with the trigger's parameters, in tests/me_host.py
    (``solver`` and the tolerances in ``run_options``), against ``exact_cglp``: the host (for its
    event count), the samples, max |dy| / max |y|; the reset counts are asserted here."""
    parameters, resets = TRIGGERS[trigger]
    solver = run_options.pop("solver", "dop853")
    md = read_model_description(str(path))
    start = {v.name: float(v.start) for v in md.modelVariables
             if v.type in ("Real", "Float64") and v.causality == "parameter"}
    host = MeHost(path, folder, parameters, sine_and_cosine if parameters.get("external_reset") else sine,
                  solver=solver)
    grid = np.arange(5e-5, STOP, 1e-4)        # no sample at a reset, where y jumps
    got = host.run(STOP, grid, ("y", "reset_count"), **run_options)
    host.close()
    exact = exact_cglp(grid, parameters["gamma"], (start["omega_r"], start["zeta_r"], start["omega_f"],
                                                    start["alpha"]), resets, AMPLITUDE, FREQUENCY)
    error = float(np.max(np.abs(got["y"] - exact)) / np.max(np.abs(exact)))
    print(f"{trigger} ({md.fmiVersion}, {solver}): max |dy|/max|y| = {error:.3g}, "
          f"resets {got['reset_count'][-1]:.0f} of {len(resets)}")
    assert got["reset_count"][-1] == len(resets)
    assert np.array_equal(got["reset_count"], np.searchsorted(resets, grid))   # each at its instant
    off = np.abs(np.array(host.reset_times) - resets)
    print(f"  reset events at most {off.max():.2g} s off the exact instants")
    assert len(host.reset_times) == len(resets) and off.max() <= 1e-9
    return host, error


@pytest.mark.parametrize("trigger", TRIGGERS)
def test_cglp_me_equals_the_exact_continuous_solution(native_fmus, tmp_path, trigger):
    parameters, resets = TRIGGERS[trigger]
    host, error = against_exact(native_fmus["CgLp"], tmp_path / "u", trigger)
    assert error <= 1e-6
    if trigger.startswith("zero crossing"):
        assert len(resets) == crossings(STOP) == 5
    # no chattering: one event to arm (u starts at 0; u_reset = 1 arms at the start) and one per crossing; the
    # band adds one per exit
    assert host.events == {"reset band": 1 + 2 * 5, "fixed instants": 8, "external": 6}.get(trigger, 1 + 5)


FMU_SETS = {"2.0": "native_fmus", "3.0": "native3_fmus"}
"""FMI version: the fixture of its native FMUs ({model: path})."""


@pytest.mark.parametrize("fmi_version", FMU_SETS)
@pytest.mark.parametrize("trigger", ["zero crossing, gamma 0", "zero crossing, gamma 0.4"])
def test_cglp_me_in_cvode_equals_the_exact_continuous_solution(request, tmp_path, trigger, fmi_version):
    """The same exact solution with fmpy's CVODE (fmpy.sundials: BDF, rtol 1e-10) as the host's
    solver: fmpy's simulate_fmu takes a continuous input from a table, set only where the
    indicators are evaluated, and CVODE stalls on it at this tolerance (mxstep before 2e-6 s with
    a 1 us table), so the host sets u = a sin(w t) at every right-hand-side evaluation."""
    path = request.getfixturevalue(FMU_SETS[fmi_version])["CgLp"]
    host, error = against_exact(path, tmp_path / "u", trigger, solver="cvode", rtol=1e-10, atol=1e-24)
    assert error <= 1e-6
    assert host.events == 1 + 5                      # one to arm, one per crossing
    assert host.counts["CVodeGetNumSteps"] > 0       # CVODE, not the fallback, integrated it


@pytest.mark.parametrize("gamma", [0.0, 0.4])
def test_cglp_me_equals_the_python_continuous_model_call_for_call(native_fmus, tmp_path, gamma):
    """components.model.cglp.ContinuousCgLp and the C model through FMI, on the same states and
    inputs: derivatives, output, indicator, step events and the jumps, with the trigger's
    rules in the sequence (start at zero, touch zero, cross through an exact zero, jump
    across zero at an event, tiny values of either sign)."""
    from ctypes import POINTER, c_double
    from components.model.cglp import ContinuousCgLp
    host = MeHost(native_fmus["CgLp"], tmp_path / "u", {"gamma": gamma})
    py = ContinuousCgLp(gamma=gamma)
    fmu, rng = host.fmu, np.random.default_rng(5)
    sequence = [0.0, 0.0, 0.3, 0.0, 0.2, -0.1, -0.1, 0.0, 0.0, 0.5, 1e-300, -1e-300, -2.0, 0.0, -1.0, 4.0]
    resets = 0
    for k, u in enumerate(sequence):
        x = rng.normal(size=4) * np.array([1e-3, 1.0, 1e-12, 1e-8])
        py.x = x.copy()
        fmu.setTime(1e-4 * k)
        fmu.setContinuousStates(x.ctypes.data_as(POINTER(c_double)), 4)
        host.set("u", u)
        dx, z = np.zeros(4), np.zeros(1)
        fmu.getDerivatives(dx.ctypes.data_as(POINTER(c_double)), 4)
        fmu.getEventIndicators(z.ctypes.data_as(POINTER(c_double)), 1)
        assert np.allclose(dx, py.derivatives(u), rtol=1e-14, atol=0.0), k
        assert z[0] == py.indicator(u) and math.isclose(host.get("y"), py.output(), rel_tol=1e-12), k
        enter, _ = fmu.completedIntegratorStep()
        assert enter == py.step_event(u), k
        fmu.enterEventMode()
        changed = fmu.newDiscreteStates()[3]
        reset = py.event_update(u)
        resets += reset
        fmu.enterContinuousTimeMode()
        assert changed == reset and np.array_equal(host.states(), py.x), k
        assert host.get("reset_count") == py.reset_count == resets, k
    assert resets == 4      # 0.2 -> -0.1, -0.1 -> (0, 0) -> 0.5, 1e-300 -> -1e-300, -1.0 -> 4.0
    host.close()


# --- 2. the sampled models against their co-simulation kind ----------------------------

def held(signal):
    """u(t) held over each sample of TS, as a 10 kHz master holds it."""
    return lambda t: {name: value(math.floor(t / TS + 1e-6) * TS) for name, value in signal.items()}


def cs_run(path, tmp_path, parameters, signal, steps, outputs):
    md = read_model_description(str(path))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    from fmpy import extract
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), unzipdir=str(tmp_path / "cs")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="cs")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    for key, value in parameters.items():
        fmu.setReal([vrs[key]], [value])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    out = {name: np.empty(steps) for name in outputs}
    for k in range(steps):
        for name, value in signal.items():
            fmu.setReal([vrs[name]], [value(k * TS)])
        for name in outputs:
            out[name][k] = fmu.getReal([vrs[name]])[0]
        fmu.doStep(k * TS, TS)
    fmu.terminate()
    fmu.freeInstance()
    return out


PLANT_SIGNAL = {"u": lambda t: 120.0 * math.sin(2 * math.pi * 150.0 * t) + 40.0 * math.sin(2 * math.pi * 900.0 * t)}


@pytest.mark.parametrize("parameters", [{}, {"amp_bandwidth": 3000.0, "mode_gain": 0.2, "gain_error": 0.1,
                                             "slew_rate": 2e5}])
def test_plant_me_equals_the_cs_kind_driven_by_the_same_held_input(native_fmus, tmp_path, parameters):
    steps = 300
    host = MeHost(native_fmus["PiezoPlant"], tmp_path / "u", parameters, held(PLANT_SIGNAL))
    grid = np.arange(steps) * TS
    me = host.run(grid[-1], grid, ("y", "h", "displacement"))
    host.close()
    cs = cs_run(native_fmus["PiezoPlant"], tmp_path, parameters, PLANT_SIGNAL, steps, ("y", "h", "displacement"))
    assert np.max(np.abs(cs["h"])) > 0                        # the hysteresis is in it
    for name in ("y", "displacement", "h"):                  # h: Bouc-Wen of v(t_k), a state with the pole
        error = float(np.max(np.abs(me[name] - cs[name])) / np.max(np.abs(cs[name])))
        print(f"PiezoPlant {parameters}: {name} max relative |ME - CS| = {error:.3g}")
        assert me[name].tobytes() == cs[name].tobytes(), (name, error)


@pytest.mark.parametrize("model,signal", [
    ("HinfController", {"u": lambda t: math.sin(2 * math.pi * 70.0 * t)}),
    ("LinearFilter", {"u": lambda t: math.sin(2 * math.pi * 70.0 * t),
                      "u_b": lambda t: math.cos(2 * math.pi * 30.0 * t)})])
def test_discrete_blocks_sample_at_time_events_with_the_cs_bits(native_fmus, tmp_path, model, signal):
    steps = 200
    host = MeHost(native_fmus[model], tmp_path / "u", {}, held(signal))
    grid = np.arange(steps) * TS
    me = host.run(grid[-1], grid, ("y",))
    host.close()
    cs = cs_run(native_fmus[model], tmp_path, {}, signal, steps, ("y",))
    assert np.max(np.abs(cs["y"])) > 0 and np.array_equal(me["y"], cs["y"])


# --- 3. FMU states and refusals --------------------------------------------------------

@pytest.mark.parametrize("model", ["CgLp", "PiezoPlant", "HinfController"])
def test_fmu_state_round_trips_bit_for_bit_in_me(native_fmus, tmp_path, model):
    inputs = sine if model == "CgLp" else held({"u": lambda t: 50.0 * math.sin(2 * math.pi * 100.0 * t)})
    host = MeHost(native_fmus[model], tmp_path / "u", {"gamma": 0.3} if model == "CgLp" else {}, inputs)
    outputs = ("y", "reset_count") if model == "CgLp" else ("y",)
    host.run(0.0123, [], outputs)
    state, time, next_event = host.fmu.getFMUstate(), host.time, host.next_time_event
    grid = np.arange(0.0124, 0.0323, 1e-4)
    first = host.run(0.0323, grid, outputs)
    host.fmu.setFMUstate(state)
    host.time, host.next_time_event = time, next_event
    again = host.run(0.0323, grid, outputs)
    blob = host.fmu.serializeFMUstate(state)
    host.fmu.setFMUstate(host.fmu.deSerializeFMUstate(blob))
    host.time, host.next_time_event = time, next_event
    third = host.run(0.0323, grid, outputs)
    host.fmu.freeFMUstate(state)
    host.close()
    for name in outputs:
        assert np.array_equal(first[name], again[name]) and np.array_equal(first[name], third[name]), name
    if model == "CgLp":
        assert first["reset_count"][-1] == 3


REFUSE = r'''
import ctypes, math, sys
from ctypes import c_double, c_int, c_uint, c_size_t, c_void_p, POINTER, CFUNCTYPE, c_char_p
so, guid, reps = sys.argv[1], sys.argv[2].encode(), 5
vr_method, vr_band, vr_u = int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
''' + __import__("c_host").CTYPES_FMU + r'''
lib.fmi2SetupExperiment.argtypes = [c_void_p, c_int, c_double, c_double, c_int, c_double]
for f in ("fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2EnterEventMode",
          "fmi2EnterContinuousTimeMode", "fmi2Terminate", "fmi2Reset", "fmi2FreeInstance"):
    getattr(lib, f).argtypes = [c_void_p]
lib.fmi2SetTime.argtypes = [c_void_p, c_double]
for f in ("fmi2SetContinuousStates", "fmi2GetContinuousStates", "fmi2GetDerivatives", "fmi2GetEventIndicators"):
    getattr(lib, f).argtypes = [c_void_p, POINTER(c_double), c_size_t]
lib.fmi2NewDiscreteStates.argtypes = [c_void_p, c_void_p]
lib.fmi2SetReal.argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_double)]
lib.fmi2SetInteger.argtypes = [c_void_p, POINTER(c_uint), c_size_t, POINTER(c_int)]
lib.fmi2DoStep.argtypes = [c_void_p, c_double, c_double, c_int]
vr = lambda v: (c_uint * 1)(v)
info = ctypes.create_string_buffer(64)
def check(label, status, text):
    assert status == 3, (label, status, seen[-1:])
    assert seen and seen[-1][0] == 3 and text in seen[-1][1] and "\n" not in seen[-1][1], (label, seen[-1:])
def ok(label, status):
    assert status == 0, (label, status, seen[-1:])
four = (c_double * 4)()
for rep in range(reps):
    c = lib.fmi2Instantiate(b"me", 0, guid, b"", ctypes.byref(cb), 0, 0)
    assert c
    ok("setup", lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0))
    ok("method 1", lib.fmi2SetInteger(c, vr(vr_method), 1, (c_int * 1)(1)))
    check("method 1 in ME", lib.fmi2EnterInitializationMode(c), "method = 1 (sampled) has no meaning in Model Exchange")
    ok("method 0", lib.fmi2SetInteger(c, vr(vr_method), 1, (c_int * 1)(0)))
    ok("band", lib.fmi2SetReal(c, vr(vr_band), 1, (c_double * 1)(-0.1)))
    check("negative band", lib.fmi2EnterInitializationMode(c), "reset_band")
    ok("band 0", lib.fmi2SetReal(c, vr(vr_band), 1, (c_double * 1)(0.0)))
    ok("enter", lib.fmi2EnterInitializationMode(c))
    ok("exit", lib.fmi2ExitInitializationMode(c))
    check("doStep in ME", lib.fmi2DoStep(c, 0.0, 1e-4, 1), "fmi2DoStep is not allowed in state 'event mode'")
    check("states in event mode", lib.fmi2SetContinuousStates(c, four, 4), "not allowed in state 'event mode'")
    ok("new discrete states", lib.fmi2NewDiscreteStates(c, info))
    ok("continuous", lib.fmi2EnterContinuousTimeMode(c))
    check("NaN time", lib.fmi2SetTime(c, math.nan), "time nan is not finite")
    four[2] = math.inf
    check("Inf state", lib.fmi2SetContinuousStates(c, four, 4), "state 3 = inf is not finite")
    four[2] = 0.0
    check("wrong nx", lib.fmi2GetDerivatives(c, four, 3), "3 derivatives asked for, CgLp has 4")
    check("NaN input", lib.fmi2SetReal(c, vr(vr_u), 1, (c_double * 1)(math.nan)), "= nan is not finite")
    check("new discrete states in continuous mode", lib.fmi2NewDiscreteStates(c, info),
          "not allowed in state 'continuous-time mode'")
    ok("time", lib.fmi2SetTime(c, 1e-3))                           # still usable
    ok("states", lib.fmi2SetContinuousStates(c, four, 4))
    ok("derivatives", lib.fmi2GetDerivatives(c, four, 4))
    ok("event mode", lib.fmi2EnterEventMode(c))
    ok("terminate", lib.fmi2Terminate(c))
    lib.fmi2FreeInstance(c)
print("ok", len(seen))
'''


def test_refused_me_calls_give_one_line_and_leave_the_instance_usable(native_fmus, tmp_path):
    import zipfile
    md = read_model_description(str(native_fmus["CgLp"]))
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    with zipfile.ZipFile(native_fmus["CgLp"]) as archive:
        (tmp_path / "m.so").write_bytes(archive.read("binaries/linux64/CgLp.so"))
    proc = subprocess.run([sys.executable, "-c", REFUSE, str(tmp_path / "m.so"), md.guid, str(vrs["method"]),
                           str(vrs["reset_band"]), str(vrs["u"])], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith("ok"), (proc.stdout + proc.stderr)[-3000:]


# --- 4. other hosts and tools ------------------------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validates_the_model_description(native_fmus, model):
    assert validate_fmu(str(native_fmus[model])) == []
    md = read_model_description(str(native_fmus[model]), validate=False)
    assert validate_model_description(md, validate_variable_names=True, validate_model_structure=True) == []
    assert md.modelExchange and md.coSimulation
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == model


def sine_csv(path, stop, step=1e-5):
    t = np.arange(0.0, stop + step / 2, step)
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["time", "u"])
        for ti in t:
            writer.writerow([repr(float(ti)), repr(AMPLITUDE * math.sin(W * ti))])
    return path


FMPY_ME = r'''
import math, sys
import numpy as np
from fmpy import simulate_fmu
path, model, stop, amplitude, w = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
inputs = None
if model == "CgLp":
    t = np.arange(0.0, stop + 5e-6, 1e-5)
    inputs = np.array(list(zip(t, amplitude * np.sin(w * t))), dtype=[("time", float), ("u", float)])
result = simulate_fmu(path, fmi_type="ModelExchange", solver="CVode", relative_tolerance=1e-6,
                      stop_time=stop, output_interval=1e-5, input=inputs)
names = result.dtype.names
assert abs(result["time"][-1] - stop) < 1e-9, result["time"][-1]
assert all(np.all(np.isfinite(result[n])) for n in names)
print("reset_count", int(result["reset_count"][-1]) if "reset_count" in names else -1, len(result))
'''


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_runs_it_as_me_with_cvode_in_an_empty_environment(native_fmus, model):
    """fmpy 0.3 sets a continuous input only where it evaluates the event indicators, not in
    CVode's right-hand side, so at tight tolerances CVode sees a right-hand side that changes
    under it and exceeds its step limit: rtol 1e-6 here (the counts, not the accuracy; the
    accuracy is the closed-form test's, whose host sets the inputs at every evaluation)."""
    proc = subprocess.run(["env", "-i", sys.executable, "-c", FMPY_ME, str(native_fmus[model]), model,
                           repr(STOP), repr(AMPLITUDE), repr(W)], capture_output=True, text=True, timeout=300,
                          cwd=Path(__file__).resolve().parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = next(printed for printed in proc.stdout.splitlines() if printed.startswith("reset_count"))
    count = int(line.split()[1])
    print(f"fmpy ME {model}: {line}")
    if model == "CgLp":
        assert count == crossings(STOP)


def last_row(path):
    with open(path) as f:
        rows = [r for r in csv.reader(f) if r]
    return dict(zip([n.strip().strip('"') for n in rows[0]], rows[-1])), len(rows) - 1


@pytest.mark.parametrize("model", MODELS)
def test_fmusim_runs_it_as_me_with_cvode(native_fmus, tmp_path, model):
    fmusim = tool("fmusim.linux64")
    options = []
    if model == "CgLp":
        options = ["--input-file", str(sine_csv(tmp_path / "in.csv", STOP))]
    proc = subprocess.run([str(fmusim), "--interface-type", "me", "--solver", "cvode", "--stop-time", repr(STOP),
                           "--output-interval", "1e-4", *options, "--output-file", str(tmp_path / "out.csv"),
                           str(native_fmus[model])], capture_output=True, text=True, timeout=300, env=PLAIN_PATH)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    row, n = last_row(tmp_path / "out.csv")
    print(f"fmusim ME {model}: {n} rows, last {row}")
    assert abs(float(row["time"]) - STOP) < 1e-9 and n > 500
    if model == "CgLp":
        assert int(float(row["reset_count"])) == crossings(STOP)


def fmucheck(fmu, folder, *options):
    binary = tool("fmuCheck.linux64")
    scratch = Path(folder) / "unpack"
    scratch.mkdir(exist_ok=True)
    proc = subprocess.run([str(binary), *options, "-t", str(scratch), "-o", str(Path(folder) / "out.csv"),
                           str(fmu)], env=PLAIN_PATH, capture_output=True, text=True, timeout=300)
    text = proc.stdout + proc.stderr
    match = SUMMARY.search(text)
    assert match and proc.returncode == 0, text[-3000:]
    return tuple(map(int, match.groups())), text


@pytest.mark.parametrize("kind", ["me", "cs"])
@pytest.mark.parametrize("model", MODELS)
def test_compliance_checker_reports_nothing_for_me_and_cs(native_fmus, tmp_path, model, kind):
    summary, text = fmucheck(native_fmus[model], tmp_path, "-k", kind, "-h", "1e-4", "-s", "0.1")
    print(f"fmuCheck -k {kind} {model}: FMU reported {summary[0]}, checker {summary[1]} warning(s) "
          f"{summary[2]} error(s)")
    bad = [line for line in text.splitlines() if re.search(r"\[(WARNING|ERROR|FATAL)\]", line)]
    assert summary == (0, 0, 0), bad


def test_compliance_checker_counts_the_crossings_in_me(native_fmus, tmp_path):
    """The checker's forward Euler with event detection at each step; it advances t += h and
    interpolates the input file, whose sine crosses zero at the same instants."""
    in_csv = sine_csv(tmp_path / "in.csv", STOP)
    summary, _ = fmucheck(native_fmus["CgLp"], tmp_path, "-k", "me", "-h", "1e-5", "-s", repr(STOP),
                          "-i", str(in_csv))
    row, _ = last_row(tmp_path / "out.csv")
    print(f"fmuCheck -k me CgLp on the sine: reset_count {row['reset_count']}, summary {summary}")
    assert summary == (0, 0, 0)
    assert int(float(row["reset_count"])) == crossings(STOP)


@pytest.mark.parametrize("model", MODELS)
def test_omsimulator_runs_it_as_me(omsimulator, native_fmus, tmp_path, model):   # noqa: F811 (the fixture)
    proc = subprocess.run([str(omsimulator), str(native_fmus[model]), "--mode=me", "--stopTime=0.1",
                           f"--resultFile={model}.csv"], cwd=tmp_path, env=PLAIN_PATH, capture_output=True,
                          text=True, timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "error" not in text.lower(), text[-3000:]
    row, n = last_row(tmp_path / f"{model}.csv")
    print(f"OMSimulator ME {model}: {n} rows, last time {row['time']}")
    assert abs(float(row["time"]) - 0.1) < 1e-9
