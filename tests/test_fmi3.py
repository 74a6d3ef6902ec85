"""The FMI 3.0 native FMUs (`rdob build --native --fmi-version 3`), against other tools.

1. Co-simulation without event mode gives the FMI 2.0 FMUs' outputs bit for bit in fmpy on a
   random input; fmpy's validate_fmu (the FMI 3.0 schema) reports nothing.
2. Co-simulation with event mode and early return, a communication step of 10 Ts, CgLp with
   fixed reset instants off the sample grid: fmusim (Reference-FMUs) records a row at each
   instant t_j = reset_phase + j reset_period (<= 1e-9 s), and reset_count counts them:
   in every row it is the number of t_j <= t, but in the row of t_j's left limit (before its event is
   handled). fmpy's event mode gives the same instants.
   The sample instants inside a long step are events too: fmi3DoStep stops at each, its outputs
   unchanged; fmpy sets the instant's input in event mode, and after fmi3UpdateDiscreteStates the
   outputs are the FMI 2.0 FMU's at that sample with that input, to the bit.
   OMSimulator runs each in co-simulation and agrees with fmpy.
3. Model exchange: fmusim (CVode) and fmpy (CVode) run each FMU; CgLp's reset_count on a sine
   equals the number of its zero crossings.
4. Wrong calls through fmpy's low-level FMI 3.0 API return fmi3Error with one line, logging on or
   off, and leave the instance usable; FMU states round-trip bit for bit in co-simulation.

The tools are looked up in ../shared/tools (RDOB_TOOLS overrides); a missing tool skips.
"""
import csv
import math
import subprocess

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave
from fmpy.validation import validate_fmu

from test_native_hosts import PLAIN_PATH, assert_equal_to_fmpy, fmpy_reference, read_omsimulator_csv, tool
from test_native_hosts import omsimulator  # noqa: F401 (a fixture)

MODELS = ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference")
TS = 1e-4
ERROR = 3
PERIOD, PHASE = 3.7 * TS, 0.3 * TS          # CgLp's fixed reset instants, off the sample grid
EVENT_STOP = 0.0105


def read_csv(path):
    with open(path) as f:
        rows = [r for r in csv.reader(f) if r]
    names = [n.strip().strip('"') for n in rows[0]]
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(names)}


# --- 1. co-simulation: the FMI 2.0 bits -----------------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation_reports_nothing(model, native3_fmus):
    assert validate_fmu(str(native3_fmus[model])) == []
    md = read_model_description(str(native3_fmus[model]))
    assert md.fmiVersion == "3.0" and md.coSimulation.hasEventMode and md.modelExchange is not None


def random_inputs(path, stop, seed):
    names = [v.name for v in read_model_description(str(path)).modelVariables if v.causality == "input"]
    if not names:
        return None
    t = np.arange(0.0, stop + TS / 2, TS)
    signals = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    signals["time"] = t
    rng = np.random.default_rng(seed)
    for name in names:
        signals[name] = rng.standard_normal(len(t))
    return signals


@pytest.mark.parametrize("model", MODELS)
def test_cs_gives_the_fmi2_outputs_bit_for_bit(model, native_fmus, native3_fmus):
    stop = 0.05
    inputs = random_inputs(native_fmus[model], stop, seed=MODELS.index(model))
    options = dict(stop_time=stop, output_interval=TS, input=inputs)
    fmi2 = simulate_fmu(str(native_fmus[model]), **options)
    fmi3 = simulate_fmu(str(native3_fmus[model]), **options)
    assert fmi2.dtype.names == fmi3.dtype.names and len(fmi2) == len(fmi3) == 501
    for name in fmi2.dtype.names:
        assert np.ascontiguousarray(fmi2[name]).tobytes() == np.ascontiguousarray(fmi3[name]).tobytes(), name
    if model == "CgLp":
        assert fmi3["reset_count"][-1] > 10


@pytest.mark.parametrize("model", MODELS)
def test_omsimulator_runs_it_without_event_mode_and_agrees_with_fmpy(omsimulator, native3_fmus,  # noqa: F811
                                                                     tmp_path, model):
    """OMSimulator 3.0 imports FMI 3.0 co-simulation (not model exchange); it ends with a step of
    ~5e-18 s, which a whole-sample block takes as no step."""
    out = tmp_path / "out.csv"
    proc = subprocess.run([str(omsimulator), str(native3_fmus[model]), "--mode=cs", "--stopTime=0.1",
                           "--stepSize=1e-4", f"--resultFile={out}"], capture_output=True, text=True, timeout=300,
                          env=PLAIN_PATH, cwd=tmp_path)
    assert proc.returncode == 0 and "error:" not in proc.stdout, (proc.stdout + proc.stderr)[-3000:]
    names, rows = read_omsimulator_csv(out)
    assert_equal_to_fmpy(model, names, rows, fmpy_reference(native3_fmus[model], names[1:]))


# --- 2. co-simulation with event mode: the reset instants handed to the importer ---------------

def fixed_instants(stop):
    """t_j = reset_phase + j reset_period up to stop, the rule of the parameters' descriptions."""
    return [PHASE + j * PERIOD for j in range(int(math.floor((stop - PHASE) / PERIOD)) + 1)]


def check_event_rows(time, reset_count, what):
    """A row at each instant; reset_count is the number of instants up to the row's time, but in a row
    recorded at an instant before its event was handled (the left limit), which does not count it yet."""
    instants = fixed_instants(EVENT_STOP)
    misses = [t for t in instants if np.min(np.abs(time - t)) > 1e-9]
    assert not misses, f"{what}: no row at {misses}"
    expected = np.array([sum(t_j <= t + 1e-9 for t_j in instants) for t in time])
    at_instant = np.array([np.min(np.abs(np.array(instants) - t)) <= 1e-9 for t in time])
    last_of_time = np.append(np.diff(time) > 1e-9, True)
    wrong = [(t, int(c), int(e)) for t, c, e, at, last in zip(time, reset_count, expected, at_instant, last_of_time)
             if not (c == e or (at and not last and c == e - 1))]
    assert not wrong, f"{what}: (t [s], reset_count, t_j <= t) {wrong[:5]}"
    assert reset_count[-1] == len(instants)
    print(f"{what}: {len(instants)} reset instants, {len(time)} rows, reset_count {int(reset_count[-1])}")


def test_fmusim_early_return_has_a_row_at_each_reset_instant(native3_fmus, tmp_path):
    fmusim = tool("fmusim.linux64")
    out = tmp_path / "out.csv"
    proc = subprocess.run([str(fmusim), "--interface-type", "cs", "--event-mode-used", "--early-return-allowed",
                           "--stop-time", repr(EVENT_STOP), "--output-interval", repr(10 * TS),
                           "--start-value", "reset_period", repr(PERIOD), "--start-value", "reset_phase", repr(PHASE),
                           "--output-file", str(out), str(native3_fmus["CgLp"])],
                          capture_output=True, text=True, timeout=120, env=PLAIN_PATH)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    rows = read_csv(out)
    check_event_rows(rows["time"], rows["reset_count"], "fmusim --event-mode-used --early-return-allowed")


def fmpy_event_run(path, early_return, **extra):
    return simulate_fmu(str(path), stop_time=EVENT_STOP, output_interval=10 * TS, use_event_mode=True,
                        early_return_allowed=early_return,
                        start_values={"reset_period": PERIOD, "reset_phase": PHASE, **extra})


def test_fmpy_event_mode_gives_the_same_instants(native3_fmus, tmp_path):
    result = fmpy_event_run(native3_fmus["CgLp"], True)
    check_event_rows(result["time"], result["reset_count"], "fmpy use_event_mode, early_return_allowed")


def test_without_early_return_the_events_are_reported_at_the_step_end(native3_fmus):
    """The step runs to its end (rows on the 10 Ts grid only), the resets are counted alike."""
    result = fmpy_event_run(native3_fmus["CgLp"], False)
    steps = result["time"] / (10 * TS)
    assert np.all((np.abs(steps - np.round(steps)) < 1e-6) | (result["time"] == EVENT_STOP))
    assert result["reset_count"][-1] == len(fixed_instants(EVENT_STOP))


def fmi2_sampled(path, inputs, steps, tmp_path):
    """The FMI 2.0 FMU sample by sample, each output read after its input is set: [(t_k, y(k), ...)]."""
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "fmi2")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="two")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    names, rows = inputs.dtype.names[1:], []
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    for k in range(steps + 1):
        fmu.setReal([vr[n] for n in names], [float(inputs[n][k]) for n in names])
        rows.append(tuple(fmu.getReal([vr[outputs[0]]]) + fmu.getInteger([vr[n] for n in outputs[1:]])))
        fmu.doStep(k * TS, TS)
    fmu.terminate()
    fmu.freeInstance()
    return rows


@pytest.mark.parametrize("model", ["HinfController", "LinearFilter", "CgLp"])
def test_sample_instants_inside_a_long_step_are_events_that_take_the_inputs(model, native_fmus, native3_fmus,
                                                                           tmp_path):
    """Communication steps of 10 Ts with early return stop at every sample instant k Ts and show its
    left limit: the outputs are those before the step (fmi3DoStep takes no sample). There this importer
    sets the input of sample k (by its index: an importer that evaluates its input table at 11 * 1e-3 s
    instead of 110 * 1e-4 s reads another last bit), and fmi3UpdateDiscreteStates takes the sample: the
    outputs are the FMI 2.0 FMU's at sample k with input k set, to the bit."""
    stop, steps = 0.02, 200
    inputs = random_inputs(native_fmus[model], stop, seed=7)
    every_sample = fmi2_sampled(native_fmus[model], inputs, steps, tmp_path)
    s = Slave(native3_fmus[model], tmp_path, eventModeUsed=True, earlyReturnAllowed=True)
    names = inputs.dtype.names[1:]
    inputs_vr = [s.vr[n] for n in names]
    outputs_vr = [v.valueReference for v in read_model_description(str(native3_fmus[model])).modelVariables
                  if v.causality == "output"]

    def take(k):
        s.fmu.setFloat64(inputs_vr, [float(inputs[n][k]) for n in names])

    def outputs():
        return tuple(s.fmu.getFloat64(outputs_vr[:1]) + (s.fmu.getInt32(outputs_vr[1:]) if len(outputs_vr) > 1 else []))

    s.fmu.enterInitializationMode()
    take(0)
    s.fmu.exitInitializationMode()
    s.fmu.updateDiscreteStates()
    s.fmu.enterStepMode()
    rows, t, k = [outputs()], 0.0, 0
    while k < steps:
        before = outputs()
        event, _, early, t = s.fmu.doStep(t, min(10 * TS, stop - t))
        k = round(t / TS)
        assert event and abs(t - k * TS) < 1e-15, (k, t)
        assert outputs() == before                            # the left limit: no sample taken yet
        s.fmu.enterEventMode()
        take(k)
        s.fmu.updateDiscreteStates()
        rows.append(outputs())
        s.fmu.enterStepMode()
    s.close()
    assert rows == every_sample


def test_an_instant_just_after_a_communication_point_is_not_taken_for_it(native3_fmus):
    """An instant 1e-5 s after the communication point 0.006 s is its own event (a 1e-5 s
    closeness test in seconds would merge the two)."""
    result = simulate_fmu(str(native3_fmus["CgLp"]), stop_time=0.0075, output_interval=1e-3, use_event_mode=True,
                          early_return_allowed=True, start_values={"reset_period": 1e-3, "reset_phase": 0.00601})
    assert np.min(np.abs(result["time"] - 0.00601)) < 1e-12 and np.min(np.abs(result["time"] - 0.006)) < 1e-12
    assert result["reset_count"][-1] == 2


# --- 3. model exchange ------------------------------------------------------------------------

FREQUENCY, ME_STOP = 50.0, 0.0555          # crossings every 10 ms: 5 up to the stop
W = 2.0 * math.pi * FREQUENCY


def crossings(stop):
    return int(math.floor(stop * W / math.pi))


def sine_table(stop, step=1e-5):
    t = np.arange(0.0, stop + step / 2, step)
    return np.array(list(zip(t, np.sin(W * t))), dtype=[("time", float), ("u", float)])


@pytest.mark.parametrize("model", MODELS)
def test_fmusim_runs_it_as_me_with_cvode(native3_fmus, tmp_path, model):
    fmusim = tool("fmusim.linux64")
    options = []
    if model == "CgLp":
        with open(tmp_path / "in.csv", "w") as f:
            f.write("time,u\n" + "".join(f"{float(t)!r},{float(u)!r}\n" for t, u in sine_table(ME_STOP)))
        options = ["--input-file", str(tmp_path / "in.csv")]
    proc = subprocess.run([str(fmusim), "--interface-type", "me", "--solver", "cvode", "--stop-time", repr(ME_STOP),
                           "--output-interval", repr(TS), *options, "--output-file", str(tmp_path / "out.csv"),
                           str(native3_fmus[model])], capture_output=True, text=True, timeout=300, env=PLAIN_PATH)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    rows = read_csv(tmp_path / "out.csv")
    assert abs(rows["time"][-1] - ME_STOP) < 1e-9 and len(rows["time"]) > 500
    assert all(np.all(np.isfinite(values)) for values in rows.values())
    if model == "CgLp":
        assert int(rows["reset_count"][-1]) == crossings(ME_STOP)


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_runs_it_as_me_with_cvode(native3_fmus, model):
    inputs = sine_table(ME_STOP) if model == "CgLp" else None
    result = simulate_fmu(str(native3_fmus[model]), fmi_type="ModelExchange", solver="CVode",
                          relative_tolerance=1e-6, stop_time=ME_STOP, output_interval=1e-5, input=inputs)
    assert abs(result["time"][-1] - ME_STOP) < 1e-9
    assert all(np.all(np.isfinite(result[name])) for name in result.dtype.names)
    if model == "CgLp":
        assert result["reset_count"][-1] == crossings(ME_STOP)


# --- 4. refusals and FMU states -----------------------------------------------------------------

class Slave:
    """One FMI 3.0 co-simulation instance through fmpy's low-level API, its log kept."""

    def __init__(self, path, tmp_path, logging_on=False, **instantiate):
        md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages = []
        self.fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "unzipped")),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="raw3")
        self.fmu.instantiate(loggingOn=logging_on, logMessage=self.log, **instantiate)

    def log(self, environment, status, category, message):
        self.messages.append((status, message.decode()))

    def status(self, call, *args):
        """The status of one call (0 for OK), and the messages it logged."""
        self.messages.clear()
        function = getattr(self.fmu, call, None)
        if function is None:       # no method in fmpy's class for it: the FMI function itself
            raw = getattr(self.fmu, "fmi3" + call[0].upper() + call[1:])
            function = lambda *values: raw(self.fmu.component, *values)   # noqa: E731
        try:
            function(*args)
            return 0, list(self.messages)
        except FMICallException as exc:
            return exc.status, list(self.messages)

    def close(self):
        self.fmu.freeInstance()


def assert_refused(result, text):
    status, messages = result
    assert status == ERROR, messages
    assert len(messages) == 1 and messages[0][0] == ERROR and "\n" not in messages[0][1], messages
    assert text in messages[0][1], messages


@pytest.mark.parametrize("logging_on", [False, True])
def test_wrong_calls_are_refused_in_one_line_and_the_instance_goes_on(native3_fmus, tmp_path, logging_on):
    s = Slave(native3_fmus["CgLp"], tmp_path, logging_on)
    vr = s.vr
    assert_refused(s.status("doStep", 0.0, TS), "fmi3DoStep is not allowed in state 'instantiated'")
    s.fmu.setFloat64([vr["gamma"]], [2.0])
    assert_refused(s.status("enterInitializationMode"), "gamma")
    s.fmu.setFloat64([vr["gamma"]], [0.5])
    assert s.status("enterInitializationMode")[0] == 0 and s.status("exitInitializationMode")[0] == 0
    assert_refused(s.status("setFloat64", [vr["y"]], [1.0]), "'y' is an output")
    assert_refused(s.status("setFloat64", [vr["omega_r"]], [1.0]), "parameter 'omega_r' is fixed")
    assert_refused(s.status("setFloat64", [vr["u"]], [math.inf]), "input 'u' = inf is not finite")
    assert_refused(s.status("getFloat64", [999]), "value reference 999 is not a variable of CgLp")
    assert_refused(s.status("getInt32", [vr["y"]]), "is a Float64, not a Int32")
    assert_refused(s.status("doStep", 0.5, TS), "does not continue from t = 0")
    assert_refused(s.status("doStep", 0.0, -TS), "must be a finite number > 0")
    assert_refused(s.status("enterEventMode"), "eventModeUsed = false")
    s.fmu.setFloat64([vr["u"]], [1.0])
    s.fmu.doStep(0.0, TS)
    s.fmu.setFloat64([vr["u"]], [-1.0])
    s.fmu.doStep(TS, TS)
    assert s.fmu.getInt32([vr["reset_count"]]) == [1]
    s.close()


def test_a_step_that_overflows_is_refused_and_rolled_back(native3_fmus, tmp_path):
    s = Slave(native3_fmus["HinfController"], tmp_path)
    vr = s.vr
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    s.fmu.setFloat64([vr["u"]], [1.0])
    s.fmu.doStep(0.0, TS)
    before = s.fmu.serializeFMUState(s.fmu.getFMUState())
    s.fmu.setFloat64([vr["u"]], [1e308])
    assert_refused(s.status("doStep", TS, TS), "makes output 'y' not finite")
    s.fmu.setFloat64([vr["u"]], [1.0])
    s.fmu.doStep(TS, TS)
    y = s.fmu.getFloat64([vr["y"]])
    s.fmu.setFMUState(s.fmu.deserializeFMUState(before))
    s.fmu.setFloat64([vr["u"]], [1.0])
    s.fmu.doStep(TS, TS)
    assert s.fmu.getFloat64([vr["y"]]) == y
    s.close()


def test_fmu_state_round_trips_bit_for_bit_in_event_mode(native3_fmus, tmp_path):
    s = Slave(native3_fmus["CgLp"], tmp_path, eventModeUsed=True, earlyReturnAllowed=True)
    vr, fmu = s.vr, s.fmu
    fmu.setFloat64([vr["reset_period"], vr["reset_phase"]], [PERIOD, PHASE])
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.updateDiscreteStates()
    fmu.enterStepMode()

    def run(t, steps):
        out = []
        for k in range(steps):
            fmu.setFloat64([vr["u"]], [math.sin(3.0e3 * t)])
            event, _, early, t_end = fmu.doStep(t, 10 * TS)
            if event:
                fmu.enterEventMode()
                fmu.updateDiscreteStates()
                fmu.enterStepMode()
            t = t_end
            out.append((t, *fmu.getFloat64([vr["y"]]), *fmu.getInt32([vr["reset_count"]])))
        return t, out

    t, _ = run(0.0, 7)
    blob = fmu.serializeFMUState(fmu.getFMUState())
    _, first = run(t, 30)
    fmu.setFMUState(fmu.deserializeFMUState(blob))
    _, again = run(t, 30)
    assert first == again and first[-1][2] > 3
    assert_refused(s.status("deserializeFMUState", blob[:-1]), "bytes, a CgLp state has")
    s.close()


def test_model_exchange_calls_in_co_simulation_are_refused(native3_fmus, tmp_path):
    s = Slave(native3_fmus["CgLp"], tmp_path)
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    assert_refused(s.status("setTime", 0.1), "fmi3SetTime is not allowed in state 'step mode'")
    s.close()
    md = read_model_description(str(native3_fmus["CgLp"]))
    me = FMU3Model(guid=md.guid, unzipDirectory=extract(str(native3_fmus["CgLp"]), str(tmp_path / "me")),
                   modelIdentifier=md.modelExchange.modelIdentifier, instanceName="me3")
    messages = []
    me.instantiate(logMessage=lambda env, status, category, message: messages.append(message.decode()))
    me.enterInitializationMode()
    me.exitInitializationMode()
    with pytest.raises(FMICallException):
        me.fmi3EnterStepMode(me.component)
    assert messages[-1].endswith("(t = 0 s)") and "model exchange" in messages[-1]
    me.freeInstance()


# --- 5. the command line ---------------------------------------------------------------------------

def test_rdob_build_writes_fmi3_fmus_that_rdob_info_reads(tmp_path, capsys):
    from orchestrator.cli import main
    assert main(["build", "--native", "--fmi-version", "3", "--out", str(tmp_path / "native3")]) == 0
    built = sorted(p.stem for p in (tmp_path / "native3").glob("*.fmu"))
    assert built == sorted(MODELS)
    assert all(read_model_description(str(p)).fmiVersion == "3.0" for p in (tmp_path / "native3").glob("*.fmu"))
    capsys.readouterr()
    assert main(["info", str(tmp_path / "native3" / "CgLp.fmu")]) == 0
    assert "FMI 3.0 co-simulation and model exchange" in capsys.readouterr().out
    assert main(["build", "--kind", "pythonfmu", "--fmi-version", "3"]) == 2
    assert "add --native" in capsys.readouterr().err
