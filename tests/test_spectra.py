"""The error's spectra: harmonic powers (joint least squares at k f0), overtone and broadband
powers, the <run>.cpsd.csv beside every run's CSV, the sweep's flat harmonic columns.

The run's numbers are checked against a numpy FFT of the e column the run wrote: the 30 Hz
reference over the first 0.9 s after settling (9000 samples, 27 whole periods), where the bin
at k f0 is exact, power 2 |X_k|^2 / N^2. The metric window itself holds 9001 samples (t >= 0.1 s
up to 1 s inclusive); its mean square is what the CPSD file ends on.
"""
import json
import shutil
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from components.model.paper import SENSOR_GAIN
from orchestrator.observer.results import (CPSD_MAX_ROWS, SPLIT_HZ, cpsd_rows, harmonic_count, harmonic_powers,
                                  read_cpsd, spectral_analysis)
from orchestrator.experiment import run
from orchestrator.sweep.runner import columns, outcome_columns
from orchestrator.sweep.spec import parse

TS = 1e-4
F0 = 30.0
NM_PER_V = 1e3 / SENSOR_GAIN


def rdob(*args):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                          timeout=300)


def fft_powers(x):
    """2 |X_k|^2 / N^2 at every bin (on a window of P whole periods, bin P k is harmonic k)."""
    return 2 * np.abs(np.fft.rfft(x)) ** 2 / x.size ** 2


# --- the estimator in closed form -----------------------------------------------------------------
AMPLITUDES = {1: 3.0, 2: 0.5, 3: 1.2, 7: 0.05, 40: 0.3, 150: 0.2}     # nm, at k x 31.7 Hz


def synthetic(n, f0, noise=0.0, seed=3):
    t = np.arange(n) * TS
    rng = np.random.default_rng(seed)
    e = 0.4 + sum(a * np.cos(2 * np.pi * k * f0 * t + 0.7 * k) for k, a in AMPLITUDES.items())
    return t, e + noise * rng.standard_normal(n)


def test_harmonic_powers_are_a_squared_over_two_on_a_non_whole_number_of_periods():
    f0, n = 31.7, 7777                              # 24.65 periods
    _, e = synthetic(n, f0)
    powers = harmonic_powers(e, TS, f0)
    assert len(powers) == harmonic_count(f0, TS) == int(5000 / f0)     # every k f0 below 5 kHz
    for k, power in powers.items():
        assert power == pytest.approx(AMPLITUDES.get(k, 0.0) ** 2 / 2, rel=1e-9, abs=1e-18), k


def test_harmonic_powers_with_noise_are_within_its_leakage():
    f0, n, sigma = 31.7, 7777, 0.1
    _, e = synthetic(n, f0, noise=sigma)
    powers = harmonic_powers(e, TS, f0)
    # the noise's share of one harmonic: 2 sigma^2 / N each for a and b, so ~ 2 sigma^2 / N in A^2/2
    spread = 2 * sigma ** 2 / n
    for k, a in AMPLITUDES.items():
        assert abs(powers[k] - a ** 2 / 2) < 2 * a * np.sqrt(spread) * 4 + 10 * spread, k
    others = [p for k, p in powers.items() if k not in AMPLITUDES]
    assert np.mean(others) == pytest.approx(spread, rel=0.3)


def test_overtone_and_broadband_sum_the_harmonics_and_the_rest():
    f0, n = 31.7, 7777
    t, e_nm = synthetic(n + 1000, f0, noise=0.05)
    metrics, (f, c) = spectral_analysis(t, e_nm / NM_PER_V, TS, f0)         # e in sensor volts
    window = e_nm[t >= 0.1]
    powers = {int(k): p for k, p in metrics["harmonics_nm2"].items()}
    assert metrics["overtone_power_nm2"] == pytest.approx(sum(p for k, p in powers.items() if k >= 2), rel=1e-12)
    fitted = sum(np.sqrt(2 * powers[k]) * np.cos(2 * np.pi * k * f0 * t[t >= 0.1] + 0.7 * k) for k in AMPLITUDES)
    assert metrics["broadband_power_nm2"] == pytest.approx(np.mean((window - fitted) ** 2), rel=1e-3)
    expected_overtones = sum(a ** 2 / 2 for k, a in AMPLITUDES.items() if k >= 2)
    assert metrics["overtone_power_nm2"] == pytest.approx(expected_overtones, rel=5e-3)
    # what is left: the constant 0.4 nm and the noise (0.05 nm), 0.16 + 0.0025 nm^2
    assert metrics["broadband_power_nm2"] == pytest.approx(0.4 ** 2 + 0.05 ** 2, rel=0.05)
    assert c[-1] == pytest.approx(np.mean(window ** 2), rel=1e-12)


def test_harmonic_powers_equal_the_fft_on_whole_periods():
    n = 9000                                                  # 27 periods of 30 Hz
    _, e = synthetic(n, F0, noise=0.3)
    powers, bins = harmonic_powers(e, TS, F0), fft_powers(e)
    for k, power in powers.items():
        assert power == pytest.approx(bins[27 * k], rel=1e-9, abs=1e-15), k


def test_no_harmonics_without_a_reference_frequency_or_a_whole_period():
    t, e = synthetic(3000, F0)
    none, _ = spectral_analysis(t, e, TS, 0.0)
    assert none["harmonics_nm2"] == {} and none["overtone_power_nm2"] == 0.0
    assert none["broadband_power_nm2"] == pytest.approx(np.mean((e[t >= 0.1] * NM_PER_V) ** 2), rel=1e-12)
    short, _ = spectral_analysis(t[:1020], e[:1020], TS, F0)        # 20 samples after settling < 1 period
    assert short["harmonics_nm2"] == {} and np.isnan(short["overtone_power_nm2"])
    assert np.isnan(short["broadband_power_nm2"]) and np.isfinite(short["rms_error_nm"])


def test_a_long_cpsd_keeps_exact_values_at_bounded_rows():
    n = 600001                                               # 60 s at 10 kHz
    t = np.arange(n) * TS
    e = np.random.default_rng(0).standard_normal(n) * 1e-3 + 1e-2 * np.sin(2 * np.pi * F0 * t)
    metrics, (f, c) = spectral_analysis(t, e, TS, F0)
    assert len(f) <= CPSD_MAX_ROWS and np.all(np.diff(f) > 0) and np.all(np.diff(c) >= 0)
    assert c[-1] == pytest.approx(np.mean((e[t >= 0.1] * NM_PER_V) ** 2), rel=1e-9)
    assert c[f < SPLIT_HZ][-1] == pytest.approx(metrics["error_energy_below_200hz_nm2"], rel=1e-12)
    assert metrics["harmonics_nm2"]["1"] == pytest.approx((1e-2 * NM_PER_V) ** 2 / 2, rel=1e-3)
    keep = cpsd_rows(300001, 12000)
    assert keep[0] == 0 and keep[-1] == 300000 and 11999 in keep and len(keep) <= CPSD_MAX_ROWS
    assert np.array_equal(cpsd_rows(4501, 180), np.arange(4501))


# --- a run's files ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dob_run(fmus, tmp_path_factory):
    out, fmu_dir = tmp_path_factory.mktemp("dob"), tmp_path_factory.mktemp("fmus")
    for path in fmus.values():
        shutil.copy(path, fmu_dir)
    proc = rdob("run", "--topology", "dob", "--stop-time", "1", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu",
                "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    head = (out / "dob.csv").read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(out / "dob.csv", delimiter=",", skiprows=1)
    t, e_nm = data[:, 0], data[:, head.index("e")] * NM_PER_V
    return out, json.loads((out / "dob.json").read_text()), t, e_nm


def test_run_harmonics_equal_an_fft_of_its_csv(dob_run):
    _, record, t, e_nm = dob_run
    window = e_nm[t >= 0.1]
    assert window.size == 9001
    m = record["metrics"]
    assert record["spectra"]["reference_frequency_hz"] == F0
    harmonics = {int(k): p for k, p in m["harmonics_nm2"].items()}
    assert sorted(harmonics) == list(range(1, 167))                    # 166 x 30 Hz = 4980 Hz < 5 kHz
    bins = fft_powers(window[:9000])                                # 27 whole periods
    strong = [k for k in harmonics if bins[27 * k] > 1e-3 * m["overtone_power_nm2"]]
    assert {1, 3, 5} <= set(strong)
    for k in strong:
        assert harmonics[k] == pytest.approx(bins[27 * k], rel=5e-3), k
    in_bins = sum(bins[27 * k] for k in harmonics)
    assert m["overtone_power_nm2"] == pytest.approx(in_bins - bins[27], rel=5e-3)
    # broadband on the whole periods: their mean square minus the bins (the 9001-sample mean square minus
    # them would be off by 0.15 nm^2: the extra sample's share of the 4190 nm^2 fundamental, not broadband)
    assert m["broadband_power_nm2"] == pytest.approx(np.mean(window[:9000] ** 2) - in_bins, rel=5e-3)
    # on the whole periods the estimator is the FFT itself
    exact = harmonic_powers(window[:9000], TS, F0)
    assert all(exact[k] == pytest.approx(bins[27 * k], rel=1e-8, abs=1e-14) for k in exact)


def test_run_cpsd_file_ends_on_the_mean_square_and_splits_at_200_hz(dob_run):
    out, record, t, e_nm = dob_run
    entry = record["spectra"]["cpsd_file"]
    assert entry["file"] == "dob.cpsd.csv" and entry["columns"] == ["frequency_hz", "cumulative_power_nm2"]
    assert (out / "dob.cpsd.csv").read_text().split("\n", 1)[0] == "frequency_hz,cumulative_power_nm2"
    f, c = read_cpsd(out / "dob.cpsd.csv")
    assert len(f) == entry["rows"] == 4501 and f[0] == 0.0 and f[-1] < 5000.0
    assert c[-1] == pytest.approx(np.mean(e_nm[t >= 0.1] ** 2), rel=1e-9)
    assert c[f < 200.0][-1] == pytest.approx(record["metrics"]["error_energy_below_200hz_nm2"], rel=1e-9)
    assert c[-1] - c[f < 200.0][-1] == pytest.approx(record["metrics"]["error_energy_above_200hz_nm2"], rel=1e-9)


def test_streamed_parquet_run_writes_the_same_cpsd(dob_run, fmu_dir, tmp_path):
    out, record, _, _ = dob_run
    proc = rdob("run", "--topology", "dob", "--stop-time", "1", "--fmu-dir", str(fmu_dir), "--kind", "pythonfmu",
                "--out", str(tmp_path / "out"), "--format", "parquet", "--record-every", "10", "--record", "e")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "dob.cpsd.csv").read_bytes() == (out / "dob.cpsd.csv").read_bytes()
    again = json.loads((tmp_path / "out" / "dob.json").read_text())
    assert again["metrics"]["harmonics_nm2"] == record["metrics"]["harmonics_nm2"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["dob.cpsd.csv", "dob.json", "dob.parquet"]


def test_in_memory_runs_without_harmonics(fmu_dir):
    openloop = run("openloop", stop_time=0.2, ref_amp=100.0, ref_freq=10.0, fmu_dir=fmu_dir)
    assert openloop.metrics["harmonics_nm2"] == {} and openloop.status["spectra"]["reference_frequency_hz"] == 0.0
    still = run("dob", stop_time=0.2, ref_freq=0.0, fmu_dir=fmu_dir)
    m = still.metrics
    assert m["harmonics_nm2"] == {} and m["overtone_power_nm2"] == 0.0
    assert m["broadband_power_nm2"] == pytest.approx(m["rms_error_nm"] ** 2, rel=1e-12)
    f, c = still.cpsd
    assert c[-1] == pytest.approx(m["rms_error_nm"] ** 2, rel=1e-12)


def test_sweep_table_flattens_the_harmonics():
    result = SimpleNamespace(status={"status": "ok", "wall_time": 1.0, "instances": {}},
                             metrics={"rms_error_nm": 1.0, "harmonics_nm2": {"1": 4.0, "2": 0.5},
                                      "largest_internal": {"signal": "up.y", "value_v": 1.0, "time_s": 0.0}})
    row = outcome_columns(result)
    assert row["harmonics_nm2.1"] == 4.0 and row["harmonics_nm2.2"] == 0.5 and "harmonics_nm2" not in row
    rows = [{"harmonics_nm2.1": 1.0, "harmonics_nm2.3": 2.0}, {"harmonics_nm2.2": 3.0}]
    spec = parse({"topology": "dob", "metrics": ["rms_error_nm", "overtone_power_nm2", "harmonics_nm2"]})
    names = columns(spec, rows)
    i = names.index("overtone_power_nm2")
    assert names[i + 1:i + 5] == ["harmonics_nm2.1", "harmonics_nm2.2", "harmonics_nm2.3", "wall_time"]
    spec = parse({"topology": "dob", "metrics": ["rms_error_nm", "overtone_power_nm2"]})   # not asked: none
    names = columns(spec, rows)
    i = names.index("overtone_power_nm2")
    assert names[i + 1] == "wall_time" and not [n for n in names if n.startswith("harmonics_nm2")]


@pytest.mark.parametrize("n", [599001, 3 * 99991, 2 ** 17 + 3, 600000, 1000])
def test_rdft_is_numpys_rfft(n):
    """The memory-bounded DFT of long windows equals numpy.fft.rfft to rounding."""
    from orchestrator.observer.results import rdft
    x = np.random.default_rng(n).standard_normal(n)
    expected = np.fft.rfft(x)
    assert np.max(np.abs(rdft(x) - expected)) <= 1e-13 * np.max(np.abs(expected))
