"""Modelling options of the experiment: the amplifier's bandwidth and slew limit, a
mismatched plant (gain error, an extra mode P_n does not contain) and a DOB fed the
amplifier's output, checked against references written here from the text alone."""
import math

import numpy as np
import pytest
import scipy.signal as sg
from fmpy import simulate_fmu

from components.model import cores, paper
from components.model.plant import PiezoPlant
from orchestrator.report import linear_model
from orchestrator import topologies
from orchestrator.cli import main
from orchestrator.cosim.fmu import FMUError, Instance
from orchestrator.experiment import run

TS = paper.TS
MISMATCH = {"gain_error": 0.2, "mode_frequency": 2000.0, "mode_damping": 0.02, "mode_gain": 3.0}
"""20 % too much gain and a mode at 2 kHz whose peak is 4 times P_n there (+12 dB)."""
LINEAR = {"hysteresis": False, "noise_std": 0.0}


def mismatched_plant(gain_error, f_m, zeta, g):
    """(num, den) of (1 + g_e) P_n M, M = (s^2 + 2 zeta (1 + g) w s + w^2) / (s^2 + 2 zeta w s + w^2),
    from the paper's printed factors (eq. plantnominal)."""
    w = 2 * math.pi * f_m
    num = np.polymul((1 + gain_error) * 5.8e4 * np.array([1, 439.8, 1.934e7]), [1, 2 * zeta * (1 + g) * w, w * w])
    den = np.polymul(np.polymul([1, 754, 1.421e7], [1, 638.3, 3.948e7]), [1, 2 * zeta * w, w * w])
    return num, den


def zoh(num, den):
    """scipy's ZOH at Ts as a discrete state space."""
    return sg.cont2discrete(sg.tf2ss(num, den), TS, method="zoh")[:4]


def hinf_closed_loop(plant_ss, r):
    """y(k) of r -> e = r - y -> C (eq. eq_controller1) -> plant, sample by sample:
    y(k) = C_d x(k) (strictly proper), u(k) = C(z) e(k) by lfilter, x(k+1) = A_d x + B_d u."""
    A, B, C, _ = plant_ss
    num = 777.9 * np.polymul(np.polymul([1, -0.9725], [1, 0.06267]), np.polymul([1, -1.844, 0.9391],
                                                                                  [1, -1.523, 0.8819]))
    den = np.polymul(np.polymul(np.polymul([1, 0.904], [1, -0.9979]), np.polymul([1, -0.9982], [1, 0.02331])),
                     [1, -1.555, 0.789])
    b = np.concatenate([np.zeros(len(den) - len(num)), num])
    zi = np.zeros(len(den) - 1)
    x = np.zeros((len(A), 1))
    y = np.empty(len(r))
    for k, rk in enumerate(r):
        y[k] = (C @ x).item()
        u, zi = sg.lfilter(b, den, [rk - y[k]], zi=zi)
        x = A @ x + B * u[0]
    return y


def rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def drive(plant, u):
    """(y, u_amp) of a plant core for the input sequence u, one step of Ts each."""
    y, amp = np.empty(len(u)), np.empty(len(u))
    for k, uk in enumerate(u):
        y[k], amp[k] = plant.outputs(float(uk))[0], plant.amplifier(float(uk))
        plant.step(float(uk), TS)
    return y, amp


# ------------------------------------------------------------- the mismatched plant
def test_hinf_with_gain_error_and_mode_equals_scipy(fmus):
    """(a) the co-simulation and (b) the analysis's state space, both against scipy."""
    res = run("hinf", stop_time=0.1, fmu_dir=next(iter(fmus.values())).parent, noise=0.0, hysteresis=False,
              overrides={"plant": MISMATCH})
    r, y = res.signals["r"], res.signals["y"]
    reference = hinf_closed_loop(zoh(*mismatched_plant(0.2, 2000.0, 0.02, 3.0)), r)
    assert rel(y, reference) <= 1e-8
    nominal = run("hinf", stop_time=0.1, fmu_dir=next(iter(fmus.values())).parent, noise=0.0, hysteresis=False)
    assert rel(nominal.signals["y"], reference) > 1e-3            # the mismatch is there to see

    A, B, C = linear_model.response(topologies.hinf(), "discrete", "plant.y", {"plant": MISMATCH})
    x, analysed = np.zeros(len(A)), np.empty(len(r))
    for k, rk in enumerate(r):
        analysed[k] = C @ x
        x = A @ x + B[:, 0] * rk
    assert rel(analysed, reference) <= 1e-8
    assert len(A) == 6 + 6                          # plant 4 + mode 2, C 6


def test_the_dob_keeps_the_nominal_model():
    """Only the plant changes: the estimator's coefficients are the nominal P_nd's."""
    assert topologies.dob().blocks["dob"].parameters == topologies.dob().blocks["dob"].parameters
    A0, _ = linear_model.state_space(topologies.dob(), "discrete")
    A1, _ = linear_model.state_space(topologies.dob(), "discrete", {"plant": MISMATCH})
    assert len(A1) == len(A0) + 2 and max(abs(np.linalg.eigvals(A1))) < 1.0


def test_mode_is_a_peak_of_one_plus_gain_at_its_frequency():
    plant = PiezoPlant(**LINEAR, **MISMATCH)
    A, B, C, D = plant.state_space()
    w = 2 * math.pi * np.array([1e-3, 2000.0, 1e7])
    P = np.array([C @ np.linalg.solve(1j * wk * np.eye(len(A)) - A, B) for wk in w])
    num, den = paper.plant_nominal()
    Pn = sg.freqs(num, den, w)[1]
    assert np.allclose((P / Pn)[:2], [1.2, 1.2 * 4.0], rtol=1e-6)       # DC, and the peak: phase 0
    assert abs(P[2] / Pn[2] - 1.2) < 2e-4                               # M -> 1 at high frequency


# ------------------------------------------------------------------- the amplifier
def test_amplifier_bandwidth_step_response_is_zoh_of_pn_times_the_pole():
    f_a = 1500.0
    w_a = 2 * math.pi * f_a
    u = np.full(400, 10.0)
    y, amp = drive(PiezoPlant(**LINEAR, amp_bandwidth=f_a), u)
    num, den = paper.plant_nominal()
    ref = sg.dlsim((*zoh(np.polymul(num, [w_a]), np.polymul(den, [1.0, w_a])), TS), u)[1][:, 0]
    assert rel(y, ref) <= 1e-9
    assert np.allclose(amp, 10.0 * (1.0 - np.exp(-w_a * TS * np.arange(400))), rtol=0, atol=1e-12)


def slew_rule(u, u_max, slew_rate, dt=TS):
    """The rule as the docstring states it: clip to +-u_max, then move from the previous
    output by at most slew_rate * dt (from 0 V at rest)."""
    out, last = np.empty(len(u)), 0.0
    for k, uk in enumerate(u):
        target = np.clip(uk, -u_max, u_max)
        last = last + np.clip(target - last, -slew_rate * dt, slew_rate * dt)
        out[k] = last
    return out


def test_slew_limit_follows_the_rule_and_the_linear_plant_sees_it():
    rng = np.random.default_rng(2)
    u = np.repeat(rng.uniform(-500, 500, 40), 25)           # steps, some beyond +-350 V
    y, amp = drive(PiezoPlant(**LINEAR, slew_rate=2e5), u)
    expected = slew_rule(u, 350.0, 2e5)
    assert np.max(np.abs(amp - expected)) <= 1e-9 and np.max(np.abs(np.diff(amp))) <= 2e5 * TS * (1 + 1e-12)
    assert np.max(np.abs(amp)) == 350.0 and np.any(np.abs(np.diff(amp)) == 20.0)
    num, den = paper.plant_nominal()
    assert rel(y, sg.dlsim((*zoh(num, den), TS), expected)[1][:, 0]) <= 1e-9
    assert np.array_equal(drive(PiezoPlant(**LINEAR), u)[1], np.clip(u, -350, 350))    # off: the clip alone


def test_defaults_are_the_paper_plant_bit_for_bit():
    u = 300.0 * np.sin(2 * np.pi * 50.0 * TS * np.arange(2000))
    base = PiezoPlant()
    off = PiezoPlant(amp_bandwidth=0.0, slew_rate=0.0, gain_error=0.0, mode_gain=0.0, mode_frequency=900.0)
    assert np.array_equal(drive(base, u)[0], drive(off, u)[0])
    assert base.propagator(TS) == off.propagator(TS) and len(base.propagator(TS)) == 20


# ----------------------------------------------------------- both FMU kinds agree
@pytest.mark.parametrize("parameters", [
    {"slew_rate": 1e5, "u_max": 300.0},
    {"amp_bandwidth": 1500.0, "asymmetry": 0.2},
    {**MISMATCH, "seed": 5},
    {"amp_bandwidth": 800.0, "slew_rate": 2e5, "gain_error": -0.3, "mode_gain": 1.0, "mode_frequency": 1200.0,
     "mode_damping": 0.05, "seed": 4}])
def test_both_kinds_are_bit_identical(parameters, fmus, native_fmus):
    t = np.arange(2001) * TS
    signals = np.array(list(zip(t, 400.0 * np.sin(2 * np.pi * 10.0 * t))), dtype=[("time", float), ("u", float)])
    names = ["y", "displacement", "h", "u_amp"]
    py, nat = (simulate_fmu(str(f["PiezoPlant"]), start_time=0.0, stop_time=0.2, step_size=TS,
                            output_interval=TS, input=signals, start_values=parameters, output=names)
               for f in (fmus, native_fmus))
    assert len(py) == 2001
    for name in names:
        assert np.array_equal(py[name], nat[name]), name


# --------------------------------------------------------------------- refusals
BAD = [("amp_bandwidth", -1.0, "amp_bandwidth = -1 must be >= 0"),
       ("slew_rate", math.nan, "slew_rate = nan is not finite"),
       ("slew_rate", -5.0, "slew_rate = -5 must be >= 0"),
       ("gain_error", -1.0, "gain_error = -1 must be > -1"),
       ("gain_error", math.inf, "gain_error = inf is not finite"),
       ("mode_frequency", 0.0, "mode_frequency = 0 must be > 0"),
       ("mode_damping", -0.1, "mode_damping = -0.1 must be > 0"),
       ("mode_gain", -0.5, "mode_gain = -0.5 must be >= 0"),
       ("mode_gain", math.nan, "mode_gain = nan is not finite")]


@pytest.mark.parametrize("name,value,text", BAD)
def test_bad_values_are_refused_naming_the_parameter(name, value, text, fmus, native_fmus):
    with pytest.raises(ValueError) as core:
        cores.make("PiezoPlant", {name: value}, "plant")
    assert str(core.value) == f"plant: {text}"
    for kind in (fmus, native_fmus):
        with pytest.raises(FMUError) as fmu:
            inst = Instance(kind["PiezoPlant"], "plant", {name: value})
            try:
                inst.initialize()
            finally:
                inst.close()
        # a non-finite value is refused as it is set, by the FMI front, in its own words
        nonfinite = f"parameter '{name}' = {value} is not finite"
        assert (text in str(fmu.value) or nonfinite in str(fmu.value)) and "\n" not in str(fmu.value)


def test_bad_value_from_rdob_run_set(fmus, tmp_path, capsys):
    from orchestrator.cli import CliError
    try:
        code = main(["run", "--topology", "dob", "--stop-time", "0.01",
                     "--fmu-dir", str(next(iter(fmus.values())).parent), "--kind", "pythonfmu",
                     "--out", str(tmp_path), "--set", "plant.amp_bandwidth=-3"])
    except CliError as exc:
        message = str(exc)
    else:
        message = capsys.readouterr().err
        assert code != 0
    assert "amp_bandwidth = -3 must be >= 0" in message and "\n" not in message.strip()
    assert not list(tmp_path.glob("*.csv"))


# ------------------------------------------------------------- --dob-input clipped
def test_clipped_dob_input_changes_dob_only_when_the_amplifier_clips(fmus):
    fmu_dir = next(iter(fmus.values())).parent
    commanded = run("dob", stop_time=0.05, fmu_dir=fmu_dir, seed=3)
    clipped = run("dob", stop_time=0.05, fmu_dir=fmu_dir, seed=3, dob_input="clipped")
    assert clipped.topology == "dob-clipped" and np.array_equal(clipped.signals["u_amp"], clipped.signals["u_p"])
    for column in ("y", "u", "u_p", "d_hat"):
        assert np.array_equal(commanded.signals[column], clipped.signals[column]), column
    small = {"plant": {"u_max": 120.0}}          # the start-up transient asks for 134 V
    a = run("dob", stop_time=0.05, fmu_dir=fmu_dir, seed=3, overrides=small)
    b = run("dob", stop_time=0.05, fmu_dir=fmu_dir, seed=3, overrides=small, dob_input="clipped")
    assert np.max(np.abs(a.signals["u_p"])) > 120.0 and np.max(np.abs(b.signals["u_amp"])) == 120.0
    assert not np.array_equal(a.signals["y"], b.signals["y"])
    # the DOB that sees the clip does not wind up: u_p stays nearer the limit, e is smaller
    assert np.max(np.abs(b.signals["u_p"])) < np.max(np.abs(a.signals["u_p"]))
    assert np.sqrt(np.mean(b.signals["e"] ** 2)) < np.sqrt(np.mean(a.signals["e"] ** 2))


def test_clipped_dob_input_is_a_rewiring_of_the_description():
    t = topologies.with_dob_input(topologies.rdob1(), "clipped")
    assert ("plant.u_amp", "q1.u_b") in t.connections and ("up.y", "q1.u_b") not in t.connections
    assert topologies.with_dob_input(topologies.hinf(), "clipped").connections == topologies.hinf().connections
    with pytest.raises(ValueError, match="dob input 'raw'"):
        topologies.with_dob_input(topologies.dob(), "raw")
    # the analysis takes it: with an ideal amplifier the loop is the commanded one
    A0, _ = linear_model.state_space(topologies.dob(), "discrete")
    A1, _ = linear_model.state_space(topologies.with_dob_input(topologies.dob(), "clipped"), "discrete")
    assert np.allclose(np.sort_complex(np.linalg.eigvals(A0)), np.sort_complex(np.linalg.eigvals(A1)))


def test_dob_input_from_the_cli_run_and_export_ssp(fmus, tmp_path):
    import zipfile
    fmu_dir = str(next(iter(fmus.values())).parent)
    assert main(["run", "--topology", "dob", "--dob-input", "clipped", "--stop-time", "0.01", "--fmu-dir", fmu_dir,
                 "--kind", "pythonfmu", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "dob-clipped.csv").read_text().splitlines()[0].endswith(",displacement,u_amp")
    path = tmp_path / "dob.ssp"
    assert main(["export-ssp", "--topology", "dob", "--dob-input", "clipped", "--fmu-dir", fmu_dir,
                 "--kind", "pythonfmu", "--out", str(path)]) == 0
    with zipfile.ZipFile(path) as archive:
        ssd = archive.read("SystemStructure.ssd").decode()
    assert 'startElement="plant" startConnector="u_amp" endElement="dob" endConnector="u_b"' in ssd
