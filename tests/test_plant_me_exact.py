"""PiezoPlant's Model Exchange without continuous states: between the 10 kHz time events the plant
is linear and time-invariant under the held input w_k, so the FMU gives its solution in closed form,
x(t_k + tau) = Phi(tau) x_k + Gamma(tau) w_k (components/native/models/piezo_plant.c), and the time
event at t_k advances x_k by the co-simulation kind's propagator.

Checked against independent references: scipy's ZOH discretization (scipy.signal.cont2discrete) and
scipy.linalg.expm on the paper's coefficients of P_n (eq. plantnominal), the co-simulation kind (fmpy's
FMU2Slave) bit for bit at the sample instants, fmusim's CVODE at its default tolerance and at 1e-8,
and the Model Exchange loop against the co-simulation loop.
"""
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave

from components.model import paper
from helpers import fmusim_me, read_csv
from orchestrator.experiment import run

TS = 1e-4
PLANT_VARIANT = {"amp_bandwidth": 3000.0, "mode_gain": 0.2, "gain_error": 0.1, "slew_rate": 2e5}


def p_n():
    """(num, den) of P_n(s) = K (s^2 + z1 s + z0) / ((s^2 + a1 s + a0)(s^2 + b1 s + b0)), the paper's numbers."""
    (zeros,), (first, second) = paper.P_N_ZEROS, paper.P_N_POLES
    return paper.P_N_GAIN * np.array(zeros), np.polymul(first, second)


def state_space(amp_bandwidth=0.0):
    """(A, B, C) of P_n (scipy.signal.tf2ss), in series after the amplifier's w_a / (s + w_a) when amp_bandwidth
    > 0 [Hz] (a state of its own: a 5th-order companion form of the product is conditioned 1e19, its expm off
    by 2e-9)."""
    A, B, C, _ = scipy.signal.tf2ss(*p_n())
    if not amp_bandwidth:
        return A, B, C
    w_a, n = 2.0 * math.pi * amp_bandwidth, len(A)
    series = np.zeros((n + 1, n + 1))
    series[:n, :n], series[:n, n], series[n, n] = A, B[:, 0], -w_a
    into = np.zeros((n + 1, 1))
    into[n, 0] = w_a
    return series, into, np.hstack([C, [[0.0]]])


def flow(A, B, tau):
    """[Phi | Gamma](tau): the first rows of scipy.linalg.expm([[A, B], [0, 0]] tau)."""
    n = len(A)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A * tau, B * tau
    E = scipy.linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def instance(cls, path, tmp_path, name, parameters):
    """An fmpy FMU2Model / FMU2Slave of ``path``, instantiated, the experiment set up at 0, the parameters set."""
    md = read_model_description(str(path))
    interface = md.modelExchange if cls is FMU2Model else md.coSimulation
    fmu = cls(guid=md.guid, unzipDirectory=extract(str(path), str(tmp_path / name)),
              modelIdentifier=interface.modelIdentifier, instanceName=name)
    fmu.instantiate()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setupExperiment(startTime=0.0)
    for key, value in parameters.items():
        if isinstance(value, bool):
            fmu.setBoolean([vr[key]], [value])
        else:
            fmu.setReal([vr[key]], [float(value)])
    return fmu, vr


def me_event(fmu, vr, u, t=None):
    """A time event: at t (None: the initialisation's event mode), u set, fmi2NewDiscreteStates, continuous-time
    mode; the next time event."""
    if t is not None:
        fmu.setTime(t)
        fmu.enterEventMode()
    fmu.setReal([vr["u"]], [u])
    info = fmu.newDiscreteStates()
    assert not info[0] and not info[2]            # no further iteration, valuesOfContinuousStatesChanged false
    fmu.enterContinuousTimeMode()
    return info[5]


def u_of(t):
    """An input past u_max = 350 V at its peaks (the clip is in it), with an offset."""
    return 15.0 + 400.0 * np.sin(2.0 * math.pi * 31.0 * t) + 40.0 * np.sin(2.0 * math.pi * 900.0 * t)


# --- the declaration ---------------------------------------------------------------------------

@pytest.mark.parametrize("version", (2, 3))
def test_the_plant_declares_no_continuous_state(native_fmus, native3_fmus, version):
    """No states, derivatives or nominals in either description; the outputs are continuous (the closed form of
    t between the events)."""
    md = read_model_description(str((native_fmus if version == 2 else native3_fmus)["PiezoPlant"]))
    assert md.modelExchange is not None and md.numberOfContinuousStates == 0
    assert not [v.name for v in md.modelVariables if v.derivative is not None or v.name.startswith(("x[", "der("))]
    assert md.derivatives == []
    assert {v.name: v.variability for v in md.modelVariables if v.causality == "output"} == \
           dict.fromkeys(("y", "displacement", "h", "u_amp"), "continuous")


# --- against scipy ----------------------------------------------------------------------------------

@pytest.mark.parametrize("tolerance", (None, 1e-8), ids=("default", "1e-8"))
def test_fmusim_me_displacement_is_scipys_zoh_of_p_n(native_fmus, tmp_path, tolerance):
    """fmusim's ME (CVODE) of the plant, hysteresis off: the displacement at every output point is y_k / sensor_gain
    of scipy's ZOH discretization of P_n driven by u(t_k) clipped at +-u_max, to 1e-12 of its maximum, at either
    tolerance (no state for CVODE to integrate)."""
    stop = 0.05
    t = np.arange(0.0, stop + 5e-6, 1e-5)
    out = tmp_path / "plant.csv"
    proc = fmusim_me(native_fmus["PiezoPlant"], list(zip(t, u_of(t))), stop, out, tolerance,
                     start_values={"hysteresis": "false"})
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    result = read_csv(out)
    steps = int(round(stop / TS))
    u = np.clip(u_of(np.arange(steps + 1) * TS), -paper.AMPLIFIER_LIMIT, paper.AMPLIFIER_LIMIT)
    assert np.max(np.abs(u_of(np.arange(steps + 1) * TS))) > paper.AMPLIFIER_LIMIT
    A, B, C = state_space()
    Ad, Bd, Cd, _, _ = scipy.signal.cont2discrete((A, B, C, np.zeros((1, 1))), TS, method="zoh")
    x, y = np.zeros(len(A)), np.zeros(steps + 1)
    for k in range(steps + 1):
        y[k] = (Cd @ x)[0]
        x = Ad @ x + Bd[:, 0] * u[k]
    want = y[np.rint(result["time"] / TS).astype(int)] / paper.SENSOR_GAIN
    assert len(result) > steps and np.max(np.abs(want)) > 1.0
    error = np.max(np.abs(result["displacement"] - want)) / np.max(np.abs(want))
    print(f"fmusim ME at tolerance {tolerance}: max |displacement - scipy ZOH| = {error:.3g} of its maximum")
    assert error <= 1e-12


@pytest.mark.parametrize("parameters", [{}, {"amp_bandwidth": 3000.0}], ids=("plant", "amplifier-pole"))
def test_outputs_between_the_events_are_the_closed_form(native_fmus, tmp_path, parameters):
    """fmi2SetTime between two events: y, displacement and u_amp are C (Phi(tau) x_k + Gamma(tau) u_k) of
    scipy.linalg.expm on P_n (times the amplifier's pole), tau = t - t_k, to 1e-12 of their maximum; the next
    time event is the next sample instant."""
    fmu, vr = instance(FMU2Model, native_fmus["PiezoPlant"], tmp_path, "m",
                       {"hysteresis": False, "noise_std": 0.0, **parameters})
    A, B, C = state_space(parameters.get("amp_bandwidth", 0.0))
    w_a = 2.0 * math.pi * parameters.get("amp_bandwidth", 0.0)
    Phi, Gamma = flow(A, B, TS)
    names = ("y", "displacement", "u_amp")
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    x, v = np.zeros(len(A)), 0.0               # scipy's state and the amplifier's output at t_k
    got, want = [], []
    for k in range(120):
        u_k = float(np.clip(u_of(k * TS), -paper.AMPLIFIER_LIMIT, paper.AMPLIFIER_LIMIT))
        next_time = me_event(fmu, vr, u_k, None if k == 0 else k * TS)
        assert next_time == pytest.approx((k + 1) * TS, rel=1e-15)
        for frac in (0.0, 0.137, 0.5, 0.93):
            t = k * TS + frac * TS
            fmu.setTime(t)
            fmu.completedIntegratorStep()
            tau = t - k * TS
            P, G = flow(A, B, tau) if tau else (np.eye(len(A)), np.zeros_like(B))
            y = (C @ (P @ x + G[:, 0] * u_k))[0]
            amp = (math.exp(-w_a * tau) * v + (1.0 - math.exp(-w_a * tau)) * u_k) if w_a else u_k
            got.append(fmu.getReal([vr[name] for name in names]))
            want.append((y, y / paper.SENSOR_GAIN, amp))
        x = Phi @ x + Gamma[:, 0] * u_k
        v = math.exp(-w_a * TS) * v + (1.0 - math.exp(-w_a * TS)) * u_k if w_a else 0.0
    fmu.terminate()
    fmu.freeInstance()
    got, want = np.array(got), np.array(want)
    for i, name in enumerate(names):
        error = np.max(np.abs(got[:, i] - want[:, i])) / np.max(np.abs(want[:, i]))
        print(f"{parameters or 'defaults'}: {name} max |FMU - expm closed form| = {error:.3g} of its maximum")
        assert np.max(np.abs(want[:, i])) > 0 and error <= 1e-12, name


# --- against the co-simulation kind -------------------------------------------------------------------

@pytest.mark.parametrize("parameters", [{}, PLANT_VARIANT], ids=("defaults", "pole-mode-slew"))
def test_me_outputs_at_the_samples_are_the_cs_bits(native_fmus, tmp_path, parameters):
    """Hysteresis and noise on, the clip in the input: at every sample instant the ME outputs (after the event)
    equal the co-simulation kind's (fmpy FMU2Slave, step Ts, the same inputs) bit for bit; between the instants
    they move (the closed form), where the co-simulation kind holds nothing."""
    path, names, steps = native_fmus["PiezoPlant"], ("y", "displacement", "h", "u_amp"), 400
    cs, vr = instance(FMU2Slave, path, tmp_path, "cs", parameters)
    me, _ = instance(FMU2Model, path, tmp_path, "me", parameters)
    for fmu in (cs, me):
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    got_cs, got_me, moved = [], [], 0
    for k in range(steps):
        u_k = float(u_of(k * TS))
        cs.setReal([vr["u"]], [u_k])
        got_cs.append(cs.getReal([vr[name] for name in names]))
        cs.doStep(k * TS, TS)
        me_event(me, vr, u_k, None if k == 0 else k * TS)
        got_me.append(me.getReal([vr[name] for name in names]))
        me.setTime((k + 0.5) * TS)
        moved += me.getReal([vr["displacement"]])[0] != got_me[-1][1]
    for fmu in (cs, me):
        fmu.terminate()
        fmu.freeInstance()
    got_cs, got_me = np.array(got_cs), np.array(got_me)
    assert np.max(np.abs(got_cs[:, 2])) > 0                                    # the hysteresis is in it
    if not parameters:
        assert np.max(np.abs(got_cs[:, 3])) == paper.AMPLIFIER_LIMIT             # and the clip
    assert got_me.tobytes() == got_cs.tobytes()
    assert moved >= steps - 2


def test_fmu_state_round_trips_between_the_events(native_fmus, tmp_path):
    """An FMU state taken off the sample grid (the last tau's propagator cached) and restored, also serialized
    into another instance, gives the continuation of the first run bit for bit."""
    path = native_fmus["PiezoPlant"]
    fmus = [instance(FMU2Model, path, tmp_path, name, {}) for name in ("a", "b")]
    for fmu, _ in fmus:
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
    (a, vr), (b, _) = fmus
    me_event(a, vr, 20.0)
    for k in range(1, 30):
        me_event(a, vr, float(u_of(k * TS)), k * TS)
    a.setTime(29.6 * TS)
    a.getReal([vr["y"]])
    state = a.getFMUstate()
    blob = a.serializeFMUstate(state)

    def go_on(fmu):
        rows = []
        for t in (29.6 * TS, 29.8 * TS):
            fmu.setTime(t)
            rows.append(fmu.getReal([vr["y"], vr["u_amp"], vr["h"]]))
        for k in range(30, 60):
            me_event(fmu, vr, float(u_of(k * TS)), k * TS)
            fmu.setTime((k + 0.3) * TS)
            rows.append(fmu.getReal([vr["y"], vr["displacement"], vr["h"]]))
        return rows

    first = go_on(a)
    a.setFMUstate(state)
    again = go_on(a)
    b.enterEventMode()
    b.enterContinuousTimeMode()
    b.setFMUstate(b.deSerializeFMUstate(blob))
    third = go_on(b)
    a.freeFMUstate(state)
    for fmu, _ in fmus:
        fmu.freeInstance()
    assert first == again == third


@pytest.mark.parametrize("executor", ("c", "python"))
@pytest.mark.parametrize("topology", ("hinf", "dob"))
def test_me_loop_without_continuous_states_is_the_cs_loop_bit_for_bit(native_fmu_dir, topology, executor):
    """hinf and dob have no continuous state in the ME loop: every block is sampled at the time events, the plant
    advanced by the CS kind's propagator there, so every recorded column has the CS loop's bits (noise and
    hysteresis on)."""
    cs = run(topology, stop_time=0.03, fmu_dir=native_fmu_dir, native=True)
    me = run(topology, stop_time=0.03, fmu_dir=native_fmu_dir, native=True, interface="me", executor=executor)
    assert me.status["executor"] == executor and me.status["interface"] == "me"
    assert set(me.signals) == set(cs.signals)
    for column in cs.signals:
        assert me.signals[column].tobytes() == cs.signals[column].tobytes(), column
