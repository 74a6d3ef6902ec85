"""What an FMI importer relies on, one finding a row: each test here names what the native FMUs
declare or what FMI 2.0.4 / 3.0 allow, and checks it in another tool (fmusim, OMSimulator, fmpy)
or against a closed form.

| finding                                                  | test                                              |
| -------------------------------------------------------- | ------------------------------------------------- |
| states carry nominals that fit their scale                | test_states_have_nominals_of_their_scale          |
| fmusim's CVODE at rtol 1e-8 integrates CgLp to the end    | test_fmusim_cvode_at_tight_tolerance_completes    |
| fmusim at its default tolerance near the tight run        | test_fmusim_cvode_default_tolerance_is_near_tight |
| Sum and Reference take any communication step             | test_sum_and_reference_take_any_step_in_fmusim    |
| OMSimulator runs the README's native dob SSP              | test_omsimulator_runs_the_native_dob_ssp          |
| Reference's ME output is continuous and declared so       | test_reference_me_output_is_continuous_r_of_t     |
| FMI 2.0 getters in Initialization Mode                    | test_fmi2_me_getters_in_initialization_mode       |
| no lazily initialised static state in the front           | test_the_front_has_no_lazily_initialised_cache    |
| FMI 3.0 XML without blank lines, time with its unit       | test_fmi3_description_is_clean_and_time_has_unit  |
| a unit on every state and derivative, der(x) in unit(x)/s | test_states_and_derivatives_have_units            |
| a non-empty requiredIntermediateVariables is accepted     | test_required_intermediate_variables_accepted     |
| event mode: the sample happens in fmi3UpdateDiscreteStates | test_event_mode_samples_in_update_discrete_states |
| event mode: the resets of the run without event mode       | test_event_mode_counts_the_resets_of_a_sine       |
| eventHandlingNeeded, lastSuccessfulTime for any step       | test_event_flags_of_a_step_between_instants       |
| no model's variables in the FMI 3.0 front                  | test_the_fmi3_front_knows_no_model                |
"""
import ctypes
import math
import re
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model
from fmpy.fmi3 import FMU3Slave

from components.model.cores import defaults, state_nominals
from helpers import PLAIN_PATH, fmusim_me, read_csv, tool
from orchestrator.export.ssp import export_ssp

FRONT = Path(__file__).resolve().parents[1] / "components" / "native" / "front"
TS = 1e-4


def ask(function, n):
    """The n values an FMI 2.0 array function of fmpy's FMU2Model writes."""
    values = (ctypes.c_double * n)()
    function(values, n)
    return list(values)


def model2(path, tmp_path, name="m"):
    """An instantiated FMI 2.0 model-exchange instance through fmpy's low-level API."""
    md = read_model_description(str(path))
    fmu = FMU2Model(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / f"unzipped-{name}")),
                    modelIdentifier=md.modelExchange.modelIdentifier, instanceName=name)
    fmu.instantiate()
    return md, fmu


# --- nominals and the importer's solver ---------------------------------------------------------

# parameters that switch on the extra mode and the amplifier pole, and move P_n's second mode
PLANT_VARIANT = {"mode_gain": 0.5, "mode_frequency": 1800.0, "amp_bandwidth": 3000.0, "Pn_b0": 2.5e7}


@pytest.mark.parametrize("model, parameters", [("PiezoPlant", {}), ("PiezoPlant", PLANT_VARIANT),
                                               ("CgLp", {}), ("CgLp", {"omega_f": 2.0e4, "omega_r": 900.0})])
def test_states_have_nominals_of_their_scale(native_fmus, tmp_path, model, parameters):
    """The nominal attributes at the defaults, and fmi2GetNominalsOfContinuousStates for the parameters
    set, are components.model.cores.state_nominals. The plant has no continuous state (its Model Exchange is
    the held-input closed form between the samples: tests/test_plant_me_exact.py), so none has a nominal."""
    md, fmu = model2(native_fmus[model], tmp_path)
    states = [v for v in md.modelVariables if v.derivative is not None]
    states = [v.derivative for v in states]
    at_defaults = state_nominals(model, defaults(model))
    assert [float(v.nominal) for v in states] == list(at_defaults)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setupExperiment(startTime=0.0)
    for name, value in parameters.items():
        fmu.setReal([vr[name]], [value])
    fmu.enterInitializationMode()
    got = ask(fmu.getNominalsOfContinuousStates, len(states))
    want = state_nominals(model, {**defaults(model), **parameters})
    np.testing.assert_allclose(got, want, rtol=1e-15)
    if model == "PiezoPlant":
        assert states == [] and md.numberOfContinuousStates == 0 and want == () and got == []
        assert [v.name for v in md.modelVariables if v.nominal is not None] == []
    else:
        assert len(want) == 4 and all(x > 0 for x in want)
    fmu.freeInstance()


def sine_rows(amplitude, frequency, offset, stop, step=1e-5):
    t = np.arange(0.0, stop + step / 2, step)
    return list(zip(t, offset + amplitude * np.sin(2 * math.pi * frequency * t)))


# inputs of this file only: a 37 Hz sine with an offset into CgLp, 80 sin(2 pi 31 t) + 15 V into the plant
ME_CASES = {"CgLp": (sine_rows(0.8, 37.0, 0.1, 0.06), 0.06, "y"),
            "PiezoPlant": (sine_rows(80.0, 31.0, 15.0, 0.05), 0.05, "displacement")}


def test_fmusim_cvode_at_tight_tolerance_completes(native_fmus, tmp_path):
    """With every nominal 1, CVODE's mxstep error stopped CgLp at rtol 1e-8 before 3e-5 s: x_L is
    ~1e-9, below its absolute tolerance."""
    rows, stop, name = ME_CASES["CgLp"]
    proc = fmusim_me(native_fmus["CgLp"], rows, stop, tmp_path / "tight.csv", tolerance=1e-8)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    result = read_csv(tmp_path / "tight.csv")
    assert abs(result["time"][-1] - stop) < 1e-9 and np.isfinite(result[name]).all()
    # the resets of the 37 Hz sine with offset 0.1: where 0.8 sin(w t) = -0.1, two a period
    w = 2 * math.pi * 37.0
    first, second = (math.pi + math.asin(0.125)) / w, (2 * math.pi - math.asin(0.125)) / w
    expected = sum(1 for k in range(4) for t in (first + k * 2 * math.pi / w, second + k * 2 * math.pi / w)
                   if t <= stop)
    assert int(result["reset_count"][-1]) == expected


CGLP_STALE_INPUT = pytest.mark.xfail(
    strict=True, reason="fmusim's CVODE right-hand side `f` sets only the time and the states, not a continuous "
    "input (only its root function and the output points do), and CgLp's lead shows the stale x_R[0] at each reset "
    "times 1600: 3.8e-2 of max |y| (4.6e-4 with the sine set in the right-hand side, tests/test_tolerance.py; "
    "docs/interop.md)")


@pytest.mark.parametrize("model", [pytest.param("CgLp", marks=CGLP_STALE_INPUT), "PiezoPlant"])
def test_fmusim_cvode_default_tolerance_is_near_tight(native_fmus, tmp_path, model):
    """fmusim's ME at its default tolerance within 1e-3 of max |.| of its --tolerance 1e-8 run. The plant has no
    continuous state (the held-input closed form): both runs give the same numbers."""
    rows, stop, name = ME_CASES[model]
    runs = []
    for tolerance in (None, 1e-8):
        out = tmp_path / f"{tolerance}.csv"
        proc = fmusim_me(native_fmus[model], rows, stop, out, tolerance)
        assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
        runs.append(read_csv(out))
    loose, tight = runs
    assert len(loose) == len(tight) and np.array_equal(loose["time"], tight["time"])
    error = np.max(np.abs(loose[name] - tight[name])) / np.max(np.abs(tight[name]))
    print(f"{model}: max |default - rtol 1e-8| = {error:.3g} of max |{name}|")
    assert error <= 1e-3


# --- what is declared holds ---------------------------------------------------------------------

@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("model", ("Sum", "Reference"))
def test_sum_and_reference_take_any_step_in_fmusim(native_fmus, native3_fmus, tmp_path, model, version):
    """canHandleVariableCommunicationStepSize: steps of 1.5e-4 s. Between sample instants the outputs
    hold the last instant's: Reference's y at t = 1.5e-4 j is r(floor(1.5 j) Ts), the closed form."""
    path = (native_fmus if version == 2 else native3_fmus)[model]
    proc = subprocess.run([str(tool("fmusim.linux64")), "--interface-type", "cs", "--stop-time", "0.006",
                           "--output-interval", "1.5e-4", "--output-file", str(tmp_path / "out.csv"), str(path)],
                          capture_output=True, text=True, timeout=120, env=PLAIN_PATH)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    result = read_csv(tmp_path / "out.csv")
    assert len(result) == 41
    if model == "Reference":
        p = defaults("Reference")
        k = np.floor(result["time"] / TS + 1e-9)
        r = p["offset"] + p["amplitude"] * np.sin(2 * math.pi * p["frequency"] * k * TS + p["phase"])
        np.testing.assert_allclose(result["y"], r, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
@pytest.mark.parametrize("stop", (1.0, 0.5))
def test_omsimulator_runs_the_native_dob_ssp(omsimulator, native_fmu_dir, tmp_path, stop):
    """The README's hand-off: OMSimulator's last step is a round-off remainder (9.4e-14 s at 1 s)."""
    ssp = export_ssp("dob", tmp_path / "dob.ssp", fmu_dir=native_fmu_dir, native=True, stop_time=stop)
    proc = subprocess.run([str(omsimulator), str(ssp), "--resultFile=dob.csv"], cwd=tmp_path, env=PLAIN_PATH,
                          capture_output=True, text=True, timeout=600)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-3000:]
    assert not re.search(r"^error:", text, re.M), text[-3000:]
    assert "0 errors" in text or "error" not in text.lower(), text[-3000:]


def test_reference_me_output_is_continuous_r_of_t(native_fmus, tmp_path):
    """In model exchange y = r(t) at the time fmi2SetTime gives, off the sample grid too, so it is
    declared continuous."""
    md, fmu = model2(native_fmus["Reference"], tmp_path)
    y = next(v for v in md.modelVariables if v.name == "y")
    assert y.variability == "continuous"
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    p = defaults("Reference")
    for t in (1.234e-4, 3.3333e-3, 0.0171):
        fmu.setTime(t)
        want = p["offset"] + p["amplitude"] * math.sin(2 * math.pi * p["frequency"] * t + p["phase"])
        assert fmu.getReal([y.valueReference])[0] == pytest.approx(want, rel=1e-14, abs=1e-16)
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("model", ("PiezoPlant", "CgLp"))
def test_fmi2_me_getters_in_initialization_mode(native_fmus, tmp_path, model):
    """FMI 2.0.4's state table allows fmi2GetDerivatives and fmi2GetNominalsOfContinuousStates in
    Initialization Mode; at rest the derivatives are 0."""
    md, fmu = model2(native_fmus[model], tmp_path)
    n = md.numberOfContinuousStates
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    assert ask(fmu.getDerivatives, n) == [0.0] * n
    assert ask(fmu.getNominalsOfContinuousStates, n) == list(state_nominals(model, defaults(model)))
    fmu.exitInitializationMode()
    fmu.terminate()
    fmu.freeInstance()


def test_the_front_has_no_lazily_initialised_cache():
    """Two threads instantiating at once must not race: no static variable that a call writes (a
    static in a function that is not const)."""
    for path in sorted(FRONT.glob("*.c")):
        for number, line in enumerate(path.read_text().splitlines(), start=1):
            if re.match(r"\s+static\s+(?!const\b|inline\b)", line):
                pytest.fail(f"{path.name}:{number}: {line.strip()}")


@pytest.mark.parametrize("model", ("PiezoPlant", "HinfController", "LinearFilter", "CgLp", "Sum", "Reference"))
def test_fmi3_description_is_clean_and_time_has_unit(native3_fmus, model):
    with zipfile.ZipFile(native3_fmus[model]) as archive:
        text = archive.read("modelDescription.xml").decode()
    assert not [n for n, line in enumerate(text.splitlines(), 1) if not line.strip()]
    md = read_model_description(str(native3_fmus[model]))
    time = next(v for v in md.modelVariables if v.causality == "independent")
    assert time.unit == "s" and "s" in [unit.name for unit in md.unitDefinitions]


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("model", ("CgLp",))      # the plant has none: tests/test_plant_me_exact.py
def test_states_and_derivatives_have_units(native_fmus, native3_fmus, model, version):
    """Each continuous state has a unit, and its derivative the unit divided by s (the base units'
    exponents: s one less, the others equal)."""
    md = read_model_description(str((native_fmus if version == 2 else native3_fmus)[model]))
    units = {unit.name: unit.baseUnit for unit in md.unitDefinitions}

    def exponents(name):
        base = units[name]
        return {k: getattr(base, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")}

    derivatives = [v for v in md.modelVariables if v.derivative is not None]
    assert len(derivatives) == md.numberOfContinuousStates > 0
    for der in derivatives:
        x = der.derivative
        assert x.unit and der.unit, (x.name, x.unit, der.name, der.unit)
        want = exponents(x.unit)
        want["s"] -= 1
        assert exponents(der.unit) == want, (x.name, x.unit, der.unit)


def test_required_intermediate_variables_accepted(native3_fmus, tmp_path):
    """FMI 3.0 fmi3InstantiateCoSimulation with requiredIntermediateVariables: the FMU provides no
    intermediate update (providesIntermediateUpdate="false") and goes on without one."""
    path = native3_fmus["HinfController"]
    md = read_model_description(str(path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "unzipped")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
    y = next(v.valueReference for v in md.modelVariables if v.name == "y")
    fmu.instantiate(requiredIntermediateVariables=[y])
    assert fmu.component is not None and ctypes.cast(fmu.component, ctypes.c_void_p).value
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.doStep(0.0, TS)
    fmu.terminate()
    fmu.freeInstance()
    proc = subprocess.run([str(tool("fmusim.linux64")), "--interface-type", "cs", "--record-intermediate-values",
                           "--stop-time", "0.001", "--output-file", str(tmp_path / "out.csv"), str(path)],
                          capture_output=True, text=True, timeout=120, env=PLAIN_PATH)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]


# --- FMI 3.0 co-simulation in event mode ---------------------------------------------------------

def slave3(path, tmp_path, **instantiate):
    md = read_model_description(str(path))
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / "unzipped3")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s3")
    fmu.instantiate(**instantiate)
    return {v.name: v.valueReference for v in md.modelVariables}, fmu


def test_event_mode_samples_in_update_discrete_states(native3_fmus, tmp_path):
    """FMI 3.0 4.2: the event at a sample instant is handled in Event Mode; fmi3DoStep shows its left
    limit. HinfController's y is unchanged by each fmi3DoStep of 1.5e-4 s with early return, and
    changes at fmi3UpdateDiscreteStates, where it is b[0] u(k) + the state's part: the input set there."""
    vr, fmu = slave3(native3_fmus["HinfController"], tmp_path, eventModeUsed=True, earlyReturnAllowed=True)
    fmu.enterInitializationMode()
    fmu.setFloat64([vr["u"]], [1.0])
    fmu.exitInitializationMode()
    fmu.updateDiscreteStates()
    fmu.enterStepMode()
    b0 = fmu.getFloat64([vr["b[0]"]])[0]
    t, unchanged, moved = 0.0, 0, 0
    for i in range(50):
        y_before = fmu.getFloat64([vr["y"]])[0]
        event, _, early, t = fmu.doStep(t, 1.5e-4)
        assert event and early and abs(t / TS - round(t / TS)) < 1e-9
        unchanged += fmu.getFloat64([vr["y"]])[0] == y_before
        fmu.enterEventMode()
        fmu.setFloat64([vr["u"]], [1.0])
        fmu.updateDiscreteStates()
        y_one = fmu.getFloat64([vr["y"]])[0]
        fmu.setFloat64([vr["u"]], [2.0])                     # direct feedthrough of the input set here
        y_two = fmu.getFloat64([vr["y"]])[0]
        moved += y_one != y_before and y_two - y_one == pytest.approx(b0, rel=1e-12)
        fmu.setFloat64([vr["u"]], [1.0])
        fmu.enterStepMode()
    fmu.terminate()
    fmu.freeInstance()
    assert (unchanged, moved) == (50, 50)


SINE_STOP = 0.0555                  # a 50 Hz sine crosses zero every 10 ms: 5 resets, the stop between two


def test_event_mode_counts_the_resets_of_a_sine(native3_fmus):
    """fmpy with event mode (with and without early return) counts CgLp's resets of the run without it.
    fmusim 0.0.39 sets an input only once in event mode (its loop applies inputs with `discrete` =
    `!settings->eventModeUsed` and at input events), so its event-mode run holds u(0): docs/interop.md."""
    t = np.arange(0.0, SINE_STOP + 5e-6, 1e-5)
    table = np.array(list(zip(t, np.sin(2 * math.pi * 50.0 * t), np.zeros_like(t))),
                     dtype=[("time", float), ("u", float), ("u_reset", float)])
    counts = []
    for event_mode, early in ((False, False), (True, True), (True, False)):
        result = simulate_fmu(str(native3_fmus["CgLp"]), stop_time=SINE_STOP, output_interval=1e-3, input=table,
                              use_event_mode=event_mode, early_return_allowed=early)
        counts.append(int(result["reset_count"][-1]))
    assert counts == [5, 5, 5]


def test_event_flags_of_a_step_between_instants(native3_fmus, tmp_path):
    """Without early return a step of 1.5e-4 s from 0 holds the sample instant 1e-4 s inside: handled
    there, so no event to hand over at 1.5e-4 s; the next step of 0.5e-4 s ends on instant 2: an event
    at its end, lastSuccessfulTime its time."""
    vr, fmu = slave3(native3_fmus["HinfController"], tmp_path, eventModeUsed=True, earlyReturnAllowed=False)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.updateDiscreteStates()
    fmu.enterStepMode()
    assert fmu.doStep(0.0, 1.5e-4) == (False, False, False, 1.5e-4)
    event, _, early, last = fmu.doStep(1.5e-4, 0.5e-4)
    assert (event, early) == (True, False) and last == pytest.approx(2e-4, rel=1e-15)
    fmu.freeInstance()


def test_the_fmi3_front_knows_no_model():
    """A model's own events come through model.h's model_next_event: no value reference of a model in
    the front."""
    text = (FRONT / "fmi3_glue.c").read_text()
    found = sorted(set(re.findall(r"\bVR_(?!time\b|Ts\b|FIRST_)\w+", text)))
    assert not found, found


# --- directional derivatives (model exchange) ----------------------------------------------------

# the plant with its pole and extra mode too; CgLp at its defaults
DD_CASES = [("PiezoPlant", {}), ("PiezoPlant", PLANT_VARIANT), ("CgLp", {})]


def _me_at(fmu, vr, md, rng, state_scale, u, initialization):
    """The instance at random states (of the states' nominals) and input u: in initialization mode, or
    past the first event in continuous-time mode."""
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    if not initialization:
        fmu.exitInitializationMode()
        fmu.newDiscreteStates()
        fmu.enterContinuousTimeMode()
    n = md.numberOfContinuousStates
    x = [float(v) for v in rng.normal(0.0, 1.0, n) * state_scale]
    if not initialization:
        fmu.setContinuousStates((ctypes.c_double * n)(*x), n)
        fmu.setTime(3.3e-5)
    fmu.setReal([vr["u"]], [u])
    return x


def _evaluate(fmu, md, vr, x, u, unknowns, initialization):
    """The unknowns at states x (continuous-time mode) and input u."""
    n = md.numberOfContinuousStates
    if not initialization:
        fmu.setContinuousStates((ctypes.c_double * n)(*x), n)
    fmu.setReal([vr["u"]], [u])
    return np.array(fmu.getReal(unknowns))


@pytest.mark.parametrize("initialization", (False, True), ids=("continuous-time", "initialization"))
@pytest.mark.parametrize("model, parameters", DD_CASES, ids=("plant", "plant-mode-pole", "cglp"))
def test_directional_derivatives_equal_central_differences(native_fmus, tmp_path, model, parameters, initialization):
    """fmi2GetDirectionalDerivative of every state derivative and Real output along random seeds of the
    states and the input equals the central difference (f(x + e v) - f(x - e v)) / 2e to 1e-6 relative;
    in initialization mode the plant's h and u_amp are functions of u through the clip and Bouc-Wen; after the
    first sample the plant (no continuous state) holds its input, and its outputs do not depend on u."""
    md, fmu = model2(native_fmus[model], tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    for name, value in parameters.items():
        fmu.setReal([vr[name]], [value])
    assert md.modelExchange.providesDirectionalDerivative
    rng = np.random.default_rng(5)
    nominals = np.array(state_nominals(model, {**defaults(model), **parameters}))
    u = 37.0 if model == "PiezoPlant" else 0.4
    x = _me_at(fmu, vr, md, rng, nominals, u, initialization)
    states = [v for v in md.modelVariables if v.derivative is not None]
    unknowns = [v.valueReference for v in states] + [v.valueReference for v in md.modelVariables
                                                     if v.causality == "output" and v.type == "Real"]
    knowns = [v.derivative.valueReference for v in states] + [vr["u"]]
    for trial in range(3):
        v_x = rng.normal(0.0, 1.0, len(states)) * nominals
        v_u = float(rng.normal(0.0, 1.0)) * (5.0 if model == "PiezoPlant" else 0.1)
        seed = list(v_x) + [v_u]
        if initialization:            # the states are at rest there: along the input only
            seed = [0.0] * len(states) + [v_u]
        got = np.array(fmu.getDirectionalDerivative(unknowns, knowns, seed))
        eps = 1e-6
        up = _evaluate(fmu, md, vr, list(np.array(x) + eps * np.array(seed[:-1])), u + eps * seed[-1], unknowns,
                       initialization)
        down = _evaluate(fmu, md, vr, list(np.array(x) - eps * np.array(seed[:-1])), u - eps * seed[-1], unknowns,
                         initialization)
        central = (up - down) / (2 * eps)
        scale = np.maximum(np.abs(central), 1e-300)
        worst = np.max(np.abs(got - central) / np.maximum(scale, np.abs(central).max() * 1e-9))
        print(f"{model} {parameters or ''} {'init' if initialization else 'ct'} trial {trial}: "
              f"max relative |J v - central difference| = {worst:.2g}")
        np.testing.assert_allclose(got, central, rtol=1e-6, atol=1e-9 * np.abs(central).max())
        _evaluate(fmu, md, vr, x, u, unknowns, initialization)
    fmu.freeInstance()


def test_fmi3_directional_derivatives_are_the_fmi2_ones(native_fmus, native3_fmus, tmp_path):
    """The same model file behind both fronts: fmi3GetDirectionalDerivative of CgLp in continuous-time
    mode at the state the FMI 2.0 test sets gives the FMI 2.0 numbers to the bit."""
    from fmpy.fmi3 import FMU3Model
    md3 = read_model_description(str(native3_fmus["CgLp"]))
    fmu3 = FMU3Model(guid=md3.guid, unzipDirectory=extract(str(native3_fmus["CgLp"]), str(tmp_path / "u3")),
                     modelIdentifier=md3.modelExchange.modelIdentifier, instanceName="m3")
    fmu3.instantiate()
    vr3 = {v.name: v.valueReference for v in md3.modelVariables}
    fmu3.enterInitializationMode(startTime=0.0)
    fmu3.exitInitializationMode()
    fmu3.updateDiscreteStates()
    fmu3.enterContinuousTimeMode()
    x = [0.3, -40.0, 2e-10, -3e-6]
    fmu3.setContinuousStates((ctypes.c_double * 4)(*x), 4)
    fmu3.setFloat64([vr3["u"]], [0.4])
    unknowns = [vr3["der(x_R[1])"], vr3["der(x_L[2])"], vr3["y"]]
    knowns = [vr3["x_R[1]"], vr3["x_L[1]"], vr3["u"]]
    got3 = fmu3.getDirectionalDerivative(unknowns, knowns, [1.0, 1e-9, 0.5])
    fmu3.freeInstance()
    md, fmu = model2(native_fmus["CgLp"], tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    fmu.setContinuousStates((ctypes.c_double * 4)(*x), 4)
    fmu.setReal([vr["u"]], [0.4])
    got2 = fmu.getDirectionalDerivative([vr["der(x_R[1])"], vr["der(x_L[2])"], vr["y"]],
                                        [vr["x_R[1]"], vr["x_L[1]"], vr["u"]], [1.0, 1e-9, 0.5])
    fmu.freeInstance()
    assert list(got3) == list(got2)
