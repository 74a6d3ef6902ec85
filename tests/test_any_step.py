"""Any communication step for the discrete blocks (HinfController, LinearFilter, CgLp),
both FMU kinds, through fmpy, against an independent sampled-data reference.

The reference is built with exact rational time (fractions of Ts), not with the
FMUs' rule (components/model/validation.py sample_instants): sample j is at j Ts and
takes the input held over the communication step [t_i, t_i + h) that contains j Ts;
an output read at t_i is that of the last sample instant j Ts <= t_i, computed
from the input sample j took. The linear blocks' sample sequence goes through
scipy.signal.lfilter; CgLp's through the repository's Python core (components/
cglp.py, tested against closed forms in test_reset.py), sample by sample.
"""
import ctypes
import math
from fractions import Fraction

import numpy as np
import pytest
import scipy.signal as sg

from components.model import cores
from orchestrator.cosim.fmu import Instance

TS = 1e-4
MODELS = ("HinfController", "LinearFilter", "CgLp")
U_B_PATH = {"b_b[1]": 0.3, "b_b[2]": 0.1, "a_b[1]": -0.5}     # LinearFilter: a non-zero u_b path
OK, ERROR = 0, 3


@pytest.fixture(params=("python", "native"))
def kind(request):
    return request.param


@pytest.fixture
def open_fmu(request, kind):
    """open_fmu(model, parameters) -> an initialised Instance of that kind (conftest)."""
    return request.getfixturevalue("instance" if kind == "python" else "native_instance")


def parameters_of(model):
    return dict(U_B_PATH) if model == "LinearFilter" else {}


def random_inputs(model, steps, seed):
    """{input: one value per communication step} (piecewise constant), sign changes for CgLp."""
    rng = np.random.default_rng(seed)
    names = ("u", "u_b") if model == "LinearFilter" else ("u",)
    return {name: rng.normal(0.0, 1.0, steps) for name in names}


def drive(inst, model, steps_in_ts, inputs):
    """Set the step's inputs, read the outputs, step: the outputs read at each t_i.
    ``steps_in_ts``: the steps as Fractions of Ts; the master passes floats."""
    outputs = ("y", "reset_count") if model == "CgLp" else ("y",)
    t, rows = Fraction(0), []
    for i, h in enumerate(steps_in_ts):
        inst.set({name: float(values[i]) for name, values in inputs.items()})
        rows.append([inst.get(name) for name in outputs])
        inst.step(float(t) * TS, float(h) * TS)
        t += h
    return np.array(rows, dtype=float)


def sample_sequence(steps_in_ts, inputs):
    """The inputs each sample j takes (the step containing j Ts, [t_i, t_i + h)) and, for
    each communication point t_i, the index of the last sample instant <= t_i."""
    starts = np.cumsum([Fraction(0)] + list(steps_in_ts))      # t_i in Ts, exact
    last = [math.floor(t) for t in starts[:-1]]                 # sample read at t_i
    owner, i = [], 0
    for j in range(last[-1] + 1):
        while starts[i + 1] <= j:                               # j Ts is in [t_i, t_{i+1})
            i += 1
        owner.append(i)
    return {name: values[owner] for name, values in inputs.items()}, np.array(last)


def reference(model, steps_in_ts, inputs):
    """Outputs at each t_i of the sampled-data system, independent of the FMUs' stepping."""
    sampled, last = sample_sequence(steps_in_ts, inputs)
    if model == "CgLp":
        core = cores.make_cglp(cores.defaults("CgLp"), TS)
        rows = []
        for e in map(float, sampled["u"]):
            rows.append((core.output(e, 0.0), core.pending_resets(e, 0.0)))
            core.update(e, 0.0)
        return np.array(rows, dtype=float)[last]
    b, a = cores.DEFAULT_TF[model]
    y = sg.lfilter(b, a, sampled["u"])
    if "u_b" in sampled:
        p = cores.defaults(model) | U_B_PATH
        y = y + sg.lfilter([p[f"b_b[{i}]"] for i in range(9)], [p[f"a_b[{i}]"] for i in range(9)],
                           sampled["u_b"])
    return y[last][:, None]


def relative_error(got, want):
    return float(np.max(np.abs(got - want)) / np.max(np.abs(want)))


@pytest.mark.parametrize("h", [Fraction(3, 2), Fraction(1, 2), Fraction(7)], ids=["1.5Ts", "0.5Ts", "7Ts"])
@pytest.mark.parametrize("model", MODELS)
def test_any_step_equals_the_sampled_data_reference(open_fmu, kind, model, h):
    steps = [h] * round(Fraction(2000) / h)           # 0.2 s at each step size
    inputs = random_inputs(model, len(steps), seed=7)
    got = drive(open_fmu(model, parameters_of(model)), model, steps, inputs)
    want = reference(model, steps, inputs)
    err = relative_error(got[:, 0], want[:, 0])
    print(f"{kind} {model} h = {float(h)} Ts: max relative difference {err:.3g}")
    if model == "CgLp":       # the same core, the same operations: the same bits
        assert want[-1, 1] > 50                      # many resets inside the samples
        np.testing.assert_array_equal(got, want)
    else:
        assert err < 1e-12


@pytest.mark.parametrize("model", MODELS)
def test_variable_steps_equal_the_sampled_data_reference(open_fmu, kind, model):
    """Steps of 0.1 .. 2.5 Ts in tenths (many end on an instant after several steps,
    several have no instant in them) and whole multiples, in random order."""
    rng = np.random.default_rng(3)
    steps = [Fraction(int(m), 10) for m in rng.integers(1, 26, 1500)]
    steps[::50] = [Fraction(int(m)) for m in rng.integers(1, 8, len(steps[::50]))]
    inputs = random_inputs(model, len(steps), seed=11)
    got = drive(open_fmu(model, parameters_of(model)), model, steps, inputs)
    want = reference(model, steps, inputs)
    err = relative_error(got[:, 0], want[:, 0])
    print(f"{kind} {model} variable steps: max relative difference {err:.3g}")
    if model == "CgLp":
        np.testing.assert_array_equal(got, want)
    else:
        assert err < 1e-12


@pytest.mark.parametrize("dwell", [0, 5], ids=["no dwell", "dwell 5 Ts"])
@pytest.mark.parametrize("h", [Fraction(1, 2), Fraction(3, 10), Fraction(3, 2)], ids=["0.5Ts", "0.3Ts", "1.5Ts"])
def test_fixed_reset_instants_count_from_their_own_time_between_samples(open_fmu, kind, h, dwell):
    """CgLp with fixed reset instants t_j = (0.3 + 3.7 j) Ts, off the grid: read at any communication
    point t_i, reset_count is the number of t_j <= t_i (a fixed instant is known in advance), not that
    of the last sample instant; with dwell_time 5 Ts an instant less than 5 Ts after the last reset is
    skipped. Exact rational instants, independent of the FMUs' sample arithmetic."""
    period, phase = Fraction(37, 10), Fraction(3, 10)
    inst = open_fmu("CgLp", {"reset_period": float(period) * TS, "reset_phase": float(phase) * TS,
                             "dwell_time": dwell * TS})
    steps = [h] * round(Fraction(200) / h)
    accepted, last = [], None
    for j in range(100):
        t_j = phase + j * period
        if last is None or t_j - last >= dwell:
            accepted.append(t_j)
            last = t_j
    t, got, want = Fraction(0), [], []
    for i, step in enumerate(steps):
        inst.set({"u": math.sin(0.01 * i)})
        got.append(inst.get("reset_count"))
        want.append(sum(t_j <= t for t_j in accepted))
        inst.step(float(t) * TS, float(step) * TS)
        t += step
    print(f"{kind} h = {float(h)} Ts, dwell {dwell} Ts: reset_count {got[-1]} at t = {float(t - h)} Ts")
    assert want[-1] > 20
    assert got == want


@pytest.mark.parametrize("model", MODELS)
def test_whole_samples_by_any_path_give_the_bits_of_steps_of_ts(open_fmu, model):
    """h = Ts throughout, and the same instants reached as 0.5 + 0.5, 0.3 + 0.7 Ts with
    the input set once per sample: bit for bit the same outputs at every instant."""
    rng = np.random.default_rng(5)
    u = rng.normal(0.0, 1.0, 400)
    outputs = ("y", "reset_count") if model == "CgLp" else ("y",)
    runs = []
    for split in ([Fraction(1)], [Fraction(1, 2)] * 2, [Fraction(3, 10), Fraction(7, 10)]):
        inst = open_fmu(model, name=f"split{len(split)}{split[0].denominator}")
        t, rows = Fraction(0), []
        for k in range(len(u)):
            inst.set({"u": float(u[k])})
            rows.append([inst.get(name) for name in outputs])
            for h in split:
                inst.step(float(t) * TS, float(h) * TS)
                t += h
        runs.append(np.array(rows))
    for other in runs[1:]:
        np.testing.assert_array_equal(runs[0], other)


def raw(inst, function, *args):
    """An FMI function's status through ctypes, bypassing fmpy's exception."""
    return getattr(inst.fmu.dll, function)(inst.fmu.component, *args)


def test_a_native_step_of_1_5e_4_on_hinfcontroller_is_ok(native_fmus):
    with Instance(native_fmus["HinfController"], "c") as inst:
        inst.initialize()
        inst.set({"u": 1.0})
        assert raw(inst, "fmi2DoStep", ctypes.c_double(0.0), ctypes.c_double(1.5e-4), 1) == OK
        b, a = cores.DEFAULT_TF["HinfController"]
        y = sg.lfilter(b, a, [1.0, 1.0])
        assert inst.get("y") == pytest.approx(y[1], rel=1e-13)   # instant Ts took u = 1


@pytest.mark.parametrize("model", MODELS)
def test_refusals_between_instants_leave_the_instance_as_it_was(open_fmu, kind, model):
    inst = open_fmu(model)
    inst.set({"u": 0.7})
    inst.step(0.0, 1.5 * TS)
    inst.set({"u": -0.2})
    before = inst.get("y")
    for t, h in ((1.5 * TS, math.nan), (1.5 * TS, math.inf), (1.5 * TS, 0.0), (1.5 * TS, -TS),
                 (2.5 * TS, TS), (TS, TS)):            # bad h; a point that skips or repeats time
        assert raw(inst, "fmi2DoStep", ctypes.c_double(t), ctypes.c_double(h), 1) == ERROR
        assert inst.get("y") == before                 # still instant 1's output
    inst.step(1.5 * TS, 0.5 * TS)                      # goes on from t = 1.5 Ts
    steps = [Fraction(3, 2), Fraction(1, 2)]
    want = reference(model, steps + [Fraction(1)], {"u": np.array([0.7, -0.2, -0.2])})
    assert inst.get("y") == pytest.approx(want[-1, 0], rel=1e-12)


def test_the_stateless_blocks_take_a_step_between_instants_and_hold_their_output(open_fmu):
    """Sum and Reference take any step too: between instants y is the last instant's."""
    ref = open_fmu("Reference")
    ref.step(0.0, 1.5 * TS)                                   # instant 1 reached, half a sample on
    assert ref.get("y") == pytest.approx(0.2 * math.sin(2 * math.pi * 30.0 * TS), rel=1e-12)
    ref.step(1.5 * TS, 0.5 * TS)                              # instant 2
    assert ref.get("y") == pytest.approx(0.2 * math.sin(2 * math.pi * 30.0 * 2 * TS), rel=1e-12)
    junction = open_fmu("Sum")
    junction.set({"u1": 1.0, "u2": 0.25})
    junction.step(0.0, 1.5 * TS)
    junction.set({"u1": 3.0})                                 # between instants: instant 1's inputs
    assert junction.get("y") == 0.75
    junction.step(1.5 * TS, 0.5 * TS)
    assert junction.get("y") == 2.75


@pytest.mark.parametrize("model", MODELS)
def test_native_fmu_state_between_instants_round_trips(native_fmus, model):
    """A state got (and serialised) between instants, with the held inputs changed
    afterwards, gives back the same outputs and the same continuation."""
    with Instance(native_fmus[model], "s", parameters_of(model)) as inst:
        inst.initialize()
        fmu = inst.fmu
        rng = np.random.default_rng(9)
        t = 0.0
        for u in rng.normal(0.0, 1.0, 30):
            inst.set({"u": float(u)})
            inst.step(t, 1.5 * TS)
            t += 1.5 * TS
        inst.step(t, 0.5 * TS)                   # now 0.5 Ts after an instant, held output
        t += 0.5 * TS
        state = fmu.getFMUstate()
        data = fmu.serializeFMUstate(state)
        inst.set({"u": 5.0})                         # after the state: not the held input

        def go_on():
            rows = [inst.get("y")]
            for k, u in enumerate((0.4, -0.9, 0.1)):
                inst.set({"u": u})
                inst.step(t + k * 0.75 * TS, 0.75 * TS)
                rows.append(inst.get("y"))
            return rows
        first = go_on()
        fmu.setFMUstate(state)
        assert go_on() == first
        restored = fmu.deSerializeFMUstate(data)
        fmu.setFMUstate(restored)
        assert go_on() == first
        fmu.freeFMUstate(state)
        fmu.freeFMUstate(restored)
