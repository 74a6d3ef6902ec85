"""Frequency-domain report sections: the introductory example (sections 2.2
and 4) and the piezo loop design (section 5), recomputed independently.

Where a claim of the paper does not hold, the test asserts that it does not
hold, with the number found; tolerances are those the sections state.
"""
import math

import numpy as np
import pytest
import scipy.signal as sg
from scipy.linalg import expm
from scipy.optimize import brentq

from components.model import cglp, paper, describing
from orchestrator.report import intro_example as ie
from orchestrator.report import piezo_design as pd
from orchestrator.report.common import FAILS, HOLDS, NOT_COMPARABLE

TS = paper.TS


def _finite(tree):
    if isinstance(tree, dict):
        return all(_finite(v) for v in tree.values())
    return isinstance(tree, float) and math.isfinite(tree)


@pytest.fixture(scope="module")
def intro(tmp_path_factory):
    out = tmp_path_factory.mktemp("intro")
    return out, ie.section(out)


@pytest.fixture(scope="module")
def piezo(tmp_path_factory):
    out = tmp_path_factory.mktemp("piezo")
    return out, pd.section(out)


def _claim(section, start):
    rows = [c for c in section.claims if c.claim.startswith(start)]
    assert len(rows) == 1, start
    return rows[0]


# ---------------------------------------------------------------- sections run
@pytest.mark.parametrize("which", ["intro", "piezo"])
def test_section_writes_figures_and_finite_summary(which, request):
    out, sec = request.getfixturevalue(which)
    assert sec.figures and sec.claims and sec.notes
    for name, caption in sec.figures:
        path = out / name
        assert path.suffix == ".png" and path.stat().st_size > 5000 and caption
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for c in sec.claims:
        assert c.verdict in (HOLDS, FAILS, NOT_COMPARABLE) and c.ours
    key = {"intro": "intro_example", "piezo": "piezo_design"}[which]
    assert list(sec.summary) == [key]
    assert _finite({k: v for k, v in sec.summary[key].items()})


def test_intro_summary_keys(intro):
    s = intro[1].summary["intro_example"]
    assert {"K", "crossover_rad_s", "peak_db"} <= set(s)
    assert set(s["peak_db"]) == {"dob", "rdob1", "rdob2"}


# ------------------------------------------------------- PID gain (section 2.2)
def _crossovers_polynomial(K):
    """Positive w with |P_n C|^2 = 1, from the polynomial in x = w^2.

    |N(jw)|^2 = K^2 (1 + x/w_i^2)(1 + x/w_1^2);
    |D(jw)|^2 = x (1 + x/w_p^2)^2 (1 + x/w_2^2)(1 + x/w_f^2)
    (the damped pair's |1 - x/w_p^2 + 2j w/w_p|^2 = (1 + x/w_p^2)^2).
    """
    lin = lambda a: np.array([1.0 / a ** 2, 1.0])          # noqa: E731  (1 + x/a^2)
    num = K ** 2 * np.polymul(lin(1e3), lin(3333.0))
    den = np.polymul(np.polymul([1.0, 0.0], np.polymul(lin(1e3), lin(1e3))),
                     np.polymul(lin(3e4), lin(1e5)))
    roots = np.roots(np.polysub(den, np.concatenate([np.zeros(len(den) - len(num)), num])))
    x = roots[(abs(roots.imag) < 1e-9 * abs(roots)) & (roots.real > 0)].real
    return np.sqrt(np.sort(x))


def _pid_freqs(K, w):
    """P_n C at w from scipy.signal.freqs of the expanded polynomials."""
    num = K * np.polymul([1 / 1e3, 1.0], [1 / 3333.0, 1.0])
    den = np.polymul(np.polymul([1.0, 0.0], [1 / 1e3 ** 2, 2 / 1e3, 1.0]),
                     np.polymul([1 / 3e4, 1.0], [1 / 1e5, 1.0]))
    return num, den, sg.freqs(num, den, worN=np.atleast_1d(w))[1]


def test_crossover_printed_gain_is_not_1e4(intro):
    s = intro[1].summary["intro_example"]
    roots = _crossovers_polynomial(33.6)
    assert roots.size == 1                                  # one crossover
    assert roots[0] == pytest.approx(s["crossover_printed_K_rad_s"], rel=1e-8)
    assert roots[0] == pytest.approx(33.58, abs=0.01)       # finding: ~33.6 rad/s, not ~1e4
    assert abs(np.log10(roots[0] / 1e4)) > 2
    _, _, L = _pid_freqs(33.6, roots[0])
    assert 180 + np.degrees(np.angle(L[0])) == pytest.approx(s["phase_margin_printed_K_deg"], abs=1e-6)
    assert s["phase_margin_printed_K_deg"] == pytest.approx(88.57, abs=0.01)
    assert _claim(intro[1], "PID of eq. eq_c").verdict == FAILS


def test_gain_for_1e4_rad_s(intro):
    s = intro[1].summary["intro_example"]
    _, _, L1 = _pid_freqs(1.0, 1e4)
    K = 1.0 / abs(L1[0])                                    # |P_n(j1e4) C(j1e4)| = 1 directly
    assert s["K"] == pytest.approx(K, rel=1e-10)
    assert K == pytest.approx(33663.6, rel=1e-5)
    assert K / 1e3 == pytest.approx(33.6, abs=0.1)          # printed 33.6 = K / w_i
    assert _crossovers_polynomial(K) == pytest.approx([1e4], rel=1e-8)
    assert s["crossover_rad_s"] == pytest.approx(1e4, rel=1e-10)
    _, _, L = _pid_freqs(K, 1e4)
    assert 180 + np.degrees(np.angle(L[0])) == pytest.approx(s["phase_margin_deg"], abs=1e-6)
    assert s["phase_margin_deg"] == pytest.approx(53.13, abs=0.01)


# ------------------------------------------------ linear DOB (Fig. fig:Example_1)
def test_linear_dob_overall_sensitivity_vs_freqs(intro):
    s = intro[1].summary["intro_example"]
    K, wq = s["K"], 1e4
    num, den, _ = _pid_freqs(K, 1.0)
    dq = [1 / wq ** 2, 2 / wq, 1.0]
    ss_num = np.polymul([1 / wq ** 2, 2 / wq, 0.0], den)   # (1 - Q) S_c = s(s/wq^2 + 2/wq) D / (D_q (D + N))
    ss_den = np.polymul(dq, np.polyadd(den, num))
    w = np.logspace(1, 7, 3001)
    ref = sg.freqs(ss_num, ss_den, worN=w)[1]
    S, S_c = ie.overall(w, K, "dob")
    np.testing.assert_allclose(S * S_c, ref, rtol=1e-9, atol=1e-14)
    w_dense = np.logspace(3.5, 5, 200001)
    ref_peak = np.abs(sg.freqs(ss_num, ss_den, worN=w_dense)[1]).max()
    assert s["peak_db"]["dob"] == pytest.approx(20 * np.log10(ref_peak), abs=1e-4)
    assert s["peak_db"]["dob"] == pytest.approx(4.105, abs=0.005)


def test_peaks_coincide_linear_dob(intro):
    s = intro[1].summary["intro_example"]
    # finding: S_c peaks 2.92 dB at 1.76e4 rad/s, 1 - Q 1.25 dB at 1.41e4 (= sqrt(2) w_q): a factor 1.24
    assert s["one_minus_q_peak_rad_s"] == pytest.approx(math.sqrt(2) * 1e4, rel=1e-4)
    assert s["one_minus_q_peak_db"] == pytest.approx(20 * np.log10(2 / math.sqrt(3)), abs=1e-6)
    assert s["sc_peak_rad_s"] == pytest.approx(1.758e4, rel=2e-3)
    assert 0.5 < s["sc_peak_rad_s"] / s["one_minus_q_peak_rad_s"] < 2
    assert s["peak_db"]["dob"] > max(s["sc_peak_db"], s["one_minus_q_peak_db"])
    assert _claim(intro[1], "Linear DOB: the |S_c| and |1 - Q| peaks").verdict == HOLDS
    # "|S_c| >= 1 for all frequencies greater than 1 kHz": finding, only above 1.40 kHz
    assert s["sc_at_least_one_above_rad_s"] / (2 * np.pi) == pytest.approx(1402, abs=2)
    assert _claim(intro[1], "|S_c| >= 1 for all").verdict == FAILS


# ------------------------------------------------------- RDOB (Fig. fig:Example_4)
def test_rdob1_filter_at_one_frequency_vs_direct(intro):
    K = intro[1].summary["intro_example"]["K"]
    w = 1e4
    q1 = 1.0 / (1j * w / 1e4 + 1.0)
    A, B, C, D, A_rho = cglp.cglp_matrices(1e4, 1.0, 1e6, 1.25)
    df = describing.describing_function([w], A, B, C, D, A_rho)[0, 0]
    exact = describing.steady_state_harmonics(w, A, B, C, D, A_rho, samples=131072)[0]
    assert exact == pytest.approx(df, rel=1e-3)             # eq. eq:tf vs exact periodic steady state
    S, _ = ie.overall([w], K, "rdob1")
    assert S[0] == pytest.approx(1.0 - q1 * df * q1, rel=1e-12)
    assert S[0] == pytest.approx(1.0 - q1 * exact * q1, rel=1e-3)


def test_rdob_peaks_and_claims(intro):
    s = intro[1].summary["intro_example"]
    pk = s["peak_db"]
    assert pk["rdob1"] == pytest.approx(2.251, abs=0.005)
    assert pk["rdob2"] == pytest.approx(0.465, abs=0.005)
    assert pk["rdob1"] < pk["dob"]                           # holds: RDOB-1 lowers the peak
    assert _claim(intro[1], "RDOB-1 lowers").verdict == HOLDS
    # paper: |S S_c| <= 1 everywhere with RDOB-2; finding: max 1.055 at ~5.3e4 rad/s
    assert s["rdob2_max_abs_SSc"] == pytest.approx(1.055, abs=0.001)
    assert s["rdob2_max_abs_SSc"] > 1.0
    assert s["peak_rad_s"]["rdob2"] == pytest.approx(5.25e4, rel=0.02)
    assert _claim(intro[1], "RDOB-2: |S x S_c| <= 1").verdict == FAILS
    assert pk["rdob2"] < pk["rdob1"] and _claim(intro[1], "RDOB-2 performs").verdict == HOLDS
    # sensitivity to omega_f: the RDOB-2 peak stays above 0 dB for 10x, 100x, 1000x
    by = s["peak_db_vs_omega_f_ratio"]
    assert by["rdob2"]["100"] == pk["rdob2"] and by["rdob1"]["100"] == pk["rdob1"]
    assert all(v > 0 for v in by["rdob2"].values())
    assert by["rdob2"]["10"] > by["rdob2"]["100"] > by["rdob2"]["1000"]
    # independent check of the RDOB-2 maximum at its frequency
    w = s["peak_rad_s"]["rdob2"]
    _, _, L = _pid_freqs(s["K"], w)
    A, B, C, D, A_rho = cglp.cglp_matrices(1e3, 1.0, 1e5, 1.25)
    df = describing.describing_function([w], A, B, C, D, A_rho)[0, 0]
    q = 1.0 / ((1j * w / 1e4) ** 2 + 2j * w / 1e4 + 1.0)
    assert abs((1 - q) / (1 + L[0] * df)) == pytest.approx(s["rdob2_max_abs_SSc"], rel=1e-9)


# -------------------------------------------------------------------- piezo
def _pnd_resp(f):
    """ZOH P_n at f [Hz] from its own state-space discretisation (expm of the augmented matrix)."""
    A, B, C, D = sg.tf2ss(*paper.plant_nominal())
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A * TS, B * TS
    E = expm(M)
    Ad, Bd = E[:n, :n], E[:n, n:]
    z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f, float)) * TS)
    x = np.linalg.solve(z[:, None, None] * np.eye(n) - Ad, np.broadcast_to(Bd, (z.size, n, 1)))
    return (C @ x)[:, 0, 0] + D[0, 0]


def _z_resp(num, den, f):
    z = np.exp(2j * np.pi * np.asarray(f, float) * TS)
    return np.polyval(num, z) / np.polyval(den, z)


def test_q_minus_90_near_228_hz(piezo):
    s = piezo[1].summary["piezo_design"]
    nq, dq = paper.q_filter()
    f90 = brentq(lambda f: np.degrees(np.angle(_z_resp(nq, dq, f))) + 90.0, 150.0, 300.0, xtol=1e-10)
    assert s["q_minus90deg_hz"] == pytest.approx(f90, abs=1e-6)
    assert abs(f90 - 228.0) <= 5.0 and f90 == pytest.approx(228.46, abs=0.02)
    assert _claim(piezo[1], "Q corner frequency").verdict == HOLDS


def test_piezo_sensitivity_peaks(piezo):
    s = piezo[1].summary["piezo_design"]
    nc, dc = paper.hinf_controller()
    nq, dq = paper.q_filter()
    f = np.linspace(1.0, 5000.0, 499901)                   # 0.01 Hz steps
    S_c = 1.0 / (1.0 + _pnd_resp(f) * _z_resp(nc, dc, f))
    S = 1.0 - _z_resp(nq, dq, f)
    i = np.argmax(abs(S_c))
    assert s["sc_peak_hz"] == pytest.approx(f[i], abs=0.5)
    assert s["sc_peak_db"] == pytest.approx(20 * np.log10(abs(S_c[i])), abs=1e-5)
    lo = (f > 250) & (f < 450)
    j = np.argmax(abs(S_c[lo]))
    assert s["sc_local_peak_hz"] == pytest.approx(f[lo][j], abs=0.5)
    k = np.argmax(abs(S))
    assert s["one_minus_q_peak_hz"] == pytest.approx(f[k], abs=0.5)
    assert s["overall_peak_db_dob"] == pytest.approx(20 * np.log10(np.abs(S * S_c).max()), abs=1e-5)
    # paper: S_c peak 'around 500 Hz'; finding: global 3336 Hz (1.10 dB), local 358 Hz (0.23 dB)
    assert s["sc_peak_hz"] == pytest.approx(3336, abs=2) and abs(s["sc_peak_hz"] - 500) > 100
    assert s["sc_local_peak_hz"] == pytest.approx(358, abs=2) and abs(s["sc_local_peak_hz"] - 500) > 100
    assert _claim(piezo[1], "Peak of the outer-loop").verdict == FAILS
    # 'slightly coinciding': the 304 Hz |1-Q| peak next to the 358 Hz |S_c| peak
    assert s["one_minus_q_peak_hz"] == pytest.approx(304, abs=1)
    assert s["overall_peak_db_dob"] > s["one_minus_q_peak_db"]
    assert _claim(piezo[1], "Q designed at the maximum").verdict == HOLDS


def test_rdob1_filter_at_228_hz_vs_direct(piezo):
    s = piezo[1].summary["piezo_design"]
    f = 228.0
    w = 2 * np.pi * f
    c = paper.CGLP_CONFIG1
    A, B, C, D, A_rho = cglp.cglp_matrices(c["omega_r"], c["zeta_r"], c["omega_f"], paper.CGLP_ALPHA)
    exact = describing.steady_state_harmonics(w, A, B, C, D, A_rho, samples=32768)[0]
    q = _z_resp(*paper.q_filter(), f)
    q1 = _z_resp(*paper.q1_filter(), f)
    q_nl = q1 * exact * (q / q1)                            # Q2 = Q / Q1, eq. div
    assert np.degrees(np.angle(exact)) == pytest.approx(s["cglp1_phase_228hz_deg"], abs=0.05)
    assert np.degrees(np.angle(q_nl)) == pytest.approx(s["q_nl_phase_228hz_deg"], abs=0.05)
    assert pd.functions()["Q_nl"](np.array([f]))[0] == pytest.approx(
        q1 * cglp.CgLp().describing_function([w])[0, 0] * (q / q1), rel=1e-9)
    # paper: ~79 deg of lead, ~11 deg of lag left (+-2 deg): both hold
    assert abs(s["cglp1_phase_228hz_deg"] - 79.0) <= 2.0
    assert abs(s["q_nl_phase_228hz_deg"] + 11.0) <= 2.0
    assert _claim(piezo[1], "Config-1 CgLp compensates").verdict == HOLDS
    assert _claim(piezo[1], "... 'resulting in just 11 deg").verdict == HOLDS
    assert s["cglp1_gain_228hz_db"] == pytest.approx(-3.31, abs=0.02)   # not 0 dB


def test_controller_df_and_overall_peaks(piezo):
    s = piezo[1].summary["piezo_design"]
    c = paper.CGLP_CONFIG2
    A, B, C, D, A_rho = cglp.cglp_matrices(c["omega_r"], c["zeta_r"], c["omega_f"], paper.CGLP_ALPHA)
    for f, ph, g in ((s["sc_peak_hz"], "cglp2_phase_at_sc_peak_deg", "cglp2_gain_at_sc_peak_db"),
                     (500.0, "cglp2_phase_500hz_deg", "cglp2_gain_500hz_db")):
        exact = describing.steady_state_harmonics(2 * np.pi * f, A, B, C, D, A_rho, samples=32768)[0]
        assert np.degrees(np.angle(exact)) == pytest.approx(s[ph], abs=0.1)
        assert 20 * np.log10(abs(exact)) == pytest.approx(s[g], abs=0.01)
    # Q_co CgLp C_rest / C is the DF itself
    fn = pd.functions()
    f = np.array([300.0, 500.0, 3000.0])
    np.testing.assert_allclose(fn["C_nl"](f) / fn["C"](f), pd.cglp2_df(f), rtol=1e-8)
    # finding: lead at the 3336 Hz peak (+40.9 deg) but none across 400-600 Hz (starts at ~488 Hz)
    assert s["cglp2_phase_at_sc_peak_deg"] == pytest.approx(40.9, abs=0.1)
    assert s["cglp2_phase_min_400_600hz_deg"] < 0 and s["cglp2_lead_onset_hz"] == pytest.approx(488, abs=2)
    assert _claim(piezo[1], "RDOB-2 controller: phase increase in the region").verdict == FAILS
    assert _claim(piezo[1], "RDOB-2 controller: phase increase at the computed").verdict == HOLDS
    # quasi-linear overall peaks: dob 3.82, rdob1 1.11 (lower), rdob2 4.35 dB (higher)
    assert s["overall_peak_db_dob"] == pytest.approx(3.823, abs=0.005)
    assert s["overall_peak_db_rdob1"] == pytest.approx(1.108, abs=0.005)
    assert s["overall_peak_db_rdob2"] == pytest.approx(4.350, abs=0.005)
    assert _claim(piezo[1], "RDOB-1 lowers the overall").verdict == HOLDS
    assert s["sc_peak_db_rdob2"] < s["sc_peak_db"]
    assert _claim(piezo[1], "RDOB-2 phase lead 'reduces").verdict == HOLDS
    assert _claim(piezo[1], "... 'and hence reduces").verdict == FAILS
    # independent value of the RDOB-2 overall sensitivity at its peak
    fp = s["overall_peak_hz_rdob2"]
    L = _pnd_resp(fp)[0] * _z_resp(*paper.hinf_controller(), fp)
    df = describing.describing_function([2 * np.pi * fp], A, B, C, D, A_rho)[0, 0]
    val = abs((1 - _z_resp(*paper.q_filter(), fp)) / (1 + L * df))
    assert 20 * np.log10(val) == pytest.approx(s["overall_peak_db_rdob2"], abs=1e-6)
