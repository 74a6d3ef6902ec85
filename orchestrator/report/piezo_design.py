"""The piezo loop design in frequency (paper section 5.3-5.6, Figs.
fig:sensi, fig:QfiltersDF, fig:controllerDF).

Discrete blocks at Ts = 1e-4 s (eqs. plantnominal -> ZOH, eq_controller1,
Q-filter, Qfilter and the splits of components.model.designs), evaluated with
scipy.signal.freqz at fs = 10 kHz up to the Nyquist frequency 5 kHz. The
CgLp enters through its continuous-time describing function (eq. eq:tf) at
omega = 2 pi f, as in the paper's figures; the overall sensitivities of the
RDOB loops are quasi-linear (DF) predictions of the design intent.
"""
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import scipy.signal as sg
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from components.model import designs, paper
from components.model.lti import z_inverse
from . import linear_model
from ..topologies import TOPOLOGIES

from . import frequency
from .common import NOT_COMPARABLE, Claim, Section, bode_axes, plt, save, verdict
from .frequency import Response, db, deg, magnitude_axes, overall_sensitivity_figure

FS = 1.0 / paper.TS
F = np.logspace(0.0, np.log10(FS / 2), 6001)       # 1 Hz .. 5 kHz
F_LOCAL_MAX = 1000.0                              # "low-frequency" local peaks of |S_c| below this [Hz]
TOL_500, TOL_228, TOL_DEG = 100.0, 5.0, 2.0


def response(ba: tuple[ArrayLike, ArrayLike], f: ArrayLike) -> np.ndarray:
    """Frequency response of lfilter-convention (b, a) at f [Hz]."""
    return sg.freqz(ba[0], ba[1], worN=np.atleast_1d(np.asarray(f, float)), fs=FS)[1]


def blocks() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(b, a) of every linear block, lfilter convention."""
    q2a = designs.q2_advanced()
    q_co, c_rest = designs.controller_split()
    return {
        "P_nd": z_inverse(*designs.p_nd()),
        "C": z_inverse(*paper.hinf_controller()),
        "Q": z_inverse(*paper.q_filter()),
        "Q1": z_inverse(*paper.q1_filter()),
        "Q2": (np.concatenate([[0.0], q2a[0]]), np.concatenate([q2a[1], [0.0]])),   # z^-1 q2_advanced
        "Q_co": q_co, "C_rest": c_rest,
    }


def _cglp_df(config: dict, f: ArrayLike) -> np.ndarray:
    return frequency.cglp_df(2 * np.pi * np.atleast_1d(f), config["omega_r"], config["zeta_r"], config["omega_f"],
                             paper.CGLP_ALPHA, 0.0)


def cglp1_df(f: ArrayLike) -> np.ndarray:
    """Config-1 CgLp (section 5.4) by its describing function at f [Hz]."""
    return _cglp_df(paper.CGLP_CONFIG1, f)


def cglp2_df(f: ArrayLike) -> np.ndarray:
    """Config-2 CgLp (section 5.4) by its describing function at f [Hz]."""
    return _cglp_df(paper.CGLP_CONFIG2, f)


def functions(B: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None) -> dict[str, Response]:
    """Named frequency responses f [Hz] -> complex array."""
    B = B or blocks()
    r = lambda name: (lambda f: response(B[name], f))    # noqa: E731
    Q, Q1, Q2, P, C, Qco, Cr = (r(n) for n in ("Q", "Q1", "Q2", "P_nd", "C", "Q_co", "C_rest"))
    fn = {
        "Q": Q,
        "Q_nl": lambda f: Q1(f) * cglp1_df(f) * Q2(f),
        "C": C,
        "C_nl": lambda f: Qco(f) * cglp2_df(f) * Cr(f),
        "S": lambda f: 1.0 - Q(f),
        "S_c": lambda f: 1.0 / (1.0 + P(f) * C(f)),
        "Q1": Q1,
    }
    fn["S_nl"] = lambda f: 1.0 - fn["Q_nl"](f)
    fn["S_c_nl"] = lambda f: 1.0 / (1.0 + P(f) * fn["C_nl"](f))
    for loop in ("dob", "rdob1", "rdob2"):      # the loops' overall sensitivities, from their topologies
        fn[loop] = lambda f, loop=loop: overall_sensitivity(loop, f, P)
    return fn


def overall_sensitivity(loop: str, f: ArrayLike, P: Response | None = None) -> np.ndarray:
    """(d -> y) / P_nd of a topology's frequency model: S S_c for the DOB, S_nl S_c for
    RDOB-1, S S_c_nl for RDOB-2 (CgLp by its describing function)."""
    P = P or (lambda f: response(blocks()["P_nd"], f))
    return _disturbance_response(f, loop) / P(f)


@frequency.cached
def _disturbance_response(f: np.ndarray, loop: str) -> np.ndarray:
    """d -> y of a topology's frequency model, d added to the plant's input."""
    return linear_model.frequency_response(TOPOLOGIES[loop](), f, "plant.u", "plant.y")


def peak(fun: Response, grid: np.ndarray = F) -> tuple[float, float]:
    return frequency.peak(fun, grid)


def local_peaks(fun: Response, grid: np.ndarray = F, f_max: float = np.inf) -> list[tuple[float, float]]:
    return frequency.local_peaks(fun, grid, f_max)


def phase_crossing(fun: Response, target_deg: float, lo: float, hi: float) -> float:
    """f in [lo, hi] where the phase of fun is target_deg (np.angle, no wrap in between)."""
    return float(brentq(lambda f: np.degrees(np.angle(fun(np.array([f]))[0])) - target_deg, lo, hi,
                        xtol=1e-9))


def _mag_axes(ax, title):
    magnitude_axes(ax, title, "Hz")


def section(out_dir: Path) -> Section:
    claims, figures, notes = [], [], []
    fn = functions()
    Q, Q_nl, C, C_nl = (fn[k](F) for k in ("Q", "Q_nl", "C", "C_nl"))
    S, S_c = fn["S"](F), fn["S_c"](F)

    # -- Fig. fig:sensi
    f_sc, sc_pk = peak(fn["S_c"])
    f_s, s_pk = peak(fn["S"])
    f_dob, dob_pk = peak(fn["dob"])
    sc_local = local_peaks(fn["S_c"], f_max=F_LOCAL_MAX)
    f_sc_lo, sc_lo = min(sc_local, key=lambda p: abs(np.log(p[0] / f_s)))    # nearest the |1-Q| peak
    f_q90 = phase_crossing(fn["Q"], -90.0, 150.0, 300.0)
    f_q3 = float(brentq(lambda f: db(fn["Q"](np.array([f])))[0] + 3.0, 100.0, 1000.0))
    f_q1_3 = float(brentq(lambda f: db(fn["Q1"](np.array([f])))[0] + 3.0, 50.0, 2000.0))

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(F, db(S), label="|S| = |1 - Q| (inner, DOB)")
    ax.plot(F, db(S_c), label="|S_c| = |1/(1 + P_nd C)| (outer)")
    ax.plot(F, db(S * S_c), "k", lw=1.6, label="|S S_c| (overall)")
    ax.axhline(0.0, c="grey", lw=0.8, ls=":")
    ax.set_ylim(-60, 10)
    _mag_axes(ax, "Piezo loop: inner and outer sensitivities (Ts = 1e-4 s)")
    figures.append((save(fig, out_dir, "fig_sensi.png"),
                    "Fig. fig:sensi: |1 - Q|, |S_c| and |S S_c| of the piezo loop (discrete, fs = 10 kHz)"))

    near500 = abs(f_sc - 500.0) <= TOL_500
    lo_text = ", ".join(f"{f:.0f} Hz ({db(v):.2f} dB)" for f, v in sc_local)
    claims.append(Claim(
        "Peak of the outer-loop sensitivity S_c 'around 500 Hz' (section 5.4, Fig. fig:sensi)", "~500 Hz",
        f"global |S_c| peak {db(sc_pk):.2f} dB at {f_sc:.0f} Hz; local maxima below 1 kHz: {lo_text}",
        verdict(near500 or any(abs(f - 500.0) <= TOL_500 for f, _ in sc_local)),
        f"tolerance +-{TOL_500:.0f} Hz on either the global peak or a local maximum below 1 kHz"))
    ratio = f_sc_lo / f_s
    coincide = (1 / 1.5 < ratio < 1.5) and dob_pk > s_pk and abs(fn["S_c"](np.array([f_s])))[0] > 1.0
    claims.append(Claim(
        "Q designed at the maximum bandwidth 'with the peaks of sensitivity slightly coinciding' (Fig. fig:sensi)",
        "", f"|1-Q| peak {db(s_pk):.2f} dB at {f_s:.0f} Hz; |S_c| local peak {db(sc_lo):.2f} dB at "
            f"{f_sc_lo:.0f} Hz; |S S_c| peak {db(dob_pk):.2f} dB at {f_dob:.0f} Hz",
        verdict(coincide),
        "criterion: an |S_c| local peak within a factor 1.5 of the |1-Q| peak, |S_c| > 1 there, and the "
        "overall peak above the |1-Q| peak"))
    claims.append(Claim(
        "Q corner frequency (phase -90 deg) approximately 228 Hz (section 5.4)", "228 Hz",
        f"{f_q90:.1f} Hz (|Q| = -3 dB at {f_q3:.0f} Hz)", verdict(abs(f_q90 - 228.0) <= TOL_228),
        f"phase of Q(e^jwTs) = -90 deg by brentq; tolerance +-{TOL_228:.0f} Hz"))
    q1_poles_hz, q1_zeros_hz = (float(np.mean(np.abs(np.log(np.roots(c)))) * FS / (2 * np.pi))
                                for c in (paper.Q1_DEN, paper.Q1_NUM))
    q1_hf_db = float(db(fn["Q1"](np.array([FS / 2]))[0]))
    claims.append(Claim(
        "Q1 noise pre-filter 'with corner frequency of 250 Hz' (eq. Qfilter)", "250 Hz",
        f"|Q1| = -3 dB at {f_q1_3:.0f} Hz; pole pair omega_n {q1_poles_hz:.0f} Hz, zero pair omega_n "
        f"{q1_zeros_hz:.1f} Hz; |Q1| = {q1_hf_db:.1f} dB at 5 kHz",
        NOT_COMPARABLE,
        "Q1 is a biproper shelf, not a low-pass with one corner: the printed 250 Hz matches its zero pair, "
        "its -3 dB point is lower"))

    # -- Fig. fig:QfiltersDF
    at228 = np.array([228.0])
    cg1_228 = cglp1_df(at228)[0]
    q_ph228 = float(np.degrees(np.angle(fn["Q"](at228)[0])))
    qnl_ph228 = float(np.degrees(np.angle(fn["Q_nl"](at228)[0])))
    qnl_ph_q90 = float(np.degrees(np.angle(fn["Q_nl"](np.array([f_q90]))[0])))
    cg1_ph228, cg1_db228 = float(np.degrees(np.angle(cg1_228))), float(db(cg1_228))
    fig, mag, ph = bode_axes("Linear Q vs RDOB-1 nonlinear filter Q1 CgLp Q2 (CgLp config-1 by its DF)")
    for H, label in ((Q, "Q (eq. Q-filter)"), (Q_nl, "Q1 CgLp Q2 (eq. DOB1Qfilter, DF)")):
        mag.plot(F, db(H), label=label)
        ph.plot(F, deg(H), label=label)
    ph.axvline(228.0, c="grey", ls=":", lw=0.8)
    mag.set_ylim(-80, 10)
    for ax in (mag, ph):
        ax.legend()
    figures.append((save(fig, out_dir, "fig_QfiltersDF.png"),
                    "Fig. fig:QfiltersDF: Q against Q1 CgLp Q2, config-1 CgLp (omega_r = 2pi 100, "
                    "omega_f = 2pi 5000, zeta_r = 0.7) by its describing function"))
    claims.append(Claim(
        "Config-1 CgLp compensates 'almost 79 deg' of phase at omega_q (section 5.4)", "~79 deg",
        f"{cg1_ph228:.2f} deg at 228 Hz (DF gain {cg1_db228:.2f} dB)",
        verdict(abs(cg1_ph228 - 79.0) <= TOL_DEG), f"describing function at 2 pi 228 rad/s; +-{TOL_DEG:g} deg"))
    claims.append(Claim(
        "... 'resulting in just 11 deg phase lag' of Q1 CgLp Q2 at omega_q instead of 90 (Fig. fig:QfiltersDF)",
        "-11 deg", f"{qnl_ph228:.2f} deg at 228 Hz (Q: {q_ph228:.2f} deg); {qnl_ph_q90:.2f} deg at "
                   f"{f_q90:.1f} Hz",
        verdict(abs(qnl_ph228 + 11.0) <= TOL_DEG),
        f"phase of Q1(e^jwTs) CgLp_DF(w) Q2(e^jwTs) with Q2 = z^-1 q2_advanced = Q/Q1; +-{TOL_DEG:g} deg"))

    # -- Fig. fig:controllerDF
    def diff_at(f: float) -> tuple[float, float]:
        d = cglp2_df(np.array([f]))[0]       # C_nl / C = CgLp_DF exactly (C = Q_co C_rest)
        return float(np.degrees(np.angle(d))), float(db(d))
    ph_pk, g_pk = diff_at(f_sc)
    ph_lo, g_lo = diff_at(f_sc_lo)
    ph_500, g_500 = diff_at(500.0)
    fig, mag, ph = bode_axes("H-infinity C vs RDOB-2 nonlinear controller Q_co CgLp C_rest (config-2 DF)")
    for H, label in ((C, "C (eq. eq_controller1)"), (C_nl, "Q_co CgLp C_rest (DF)")):
        mag.plot(F, db(H), label=label)
        ph.plot(F, deg(H), label=label)
    for ax in (mag, ph):
        ax.axvline(f_sc, c="grey", ls=":", lw=0.8)
        ax.axvline(f_sc_lo, c="grey", ls="--", lw=0.8)
        ax.legend()
    figures.append((save(fig, out_dir, "fig_controllerDF.png"),
                    "Fig. fig:controllerDF: C against Q_co CgLp C_rest, config-2 CgLp (omega_r = 2pi 700, "
                    "omega_f = 2pi 5000, zeta_r = 0.7) by its DF; dotted: global |S_c| peak, dashed: its "
                    "low-frequency local peak"))
    band = np.linspace(500.0 - TOL_500, 500.0 + TOL_500, 201)
    band_ph = np.degrees(np.angle(cglp2_df(band)))
    f_lead0 = float(brentq(lambda f: np.degrees(np.angle(cglp2_df(np.array([f]))[0])), 300.0, 700.0))
    claims.append(Claim(
        "RDOB-2 controller: phase increase in the region of the sensitivity peak, read as the paper's "
        "'around 500 Hz' (Fig. fig:controllerDF, section 5.4)", "phase lead ~500 Hz",
        f"{band_ph.min():+.1f} .. {band_ph.max():+.1f} deg over {500 - TOL_500:.0f}-{500 + TOL_500:.0f} Hz "
        f"({ph_500:+.1f} deg / {g_500:+.2f} dB at 500 Hz); lead only above {f_lead0:.0f} Hz; "
        f"{ph_lo:+.1f} deg / {g_lo:+.2f} dB at the {f_sc_lo:.0f} Hz local |S_c| peak",
        verdict(band_ph.min() > 0.0),
        "phase of Q_co CgLp C_rest relative to C (= the config-2 DF, since C = Q_co C_rest) must be a lead "
        "across 500 +- 100 Hz"))
    claims.append(Claim(
        "RDOB-2 controller: phase increase at the computed |S_c| peak (Fig. fig:controllerDF)", "",
        f"{ph_pk:+.1f} deg / {g_pk:+.2f} dB at the {f_sc:.0f} Hz global |S_c| peak",
        verdict(ph_pk > 0.0), "same ratio, at the global maximum of |S_c| over 1 Hz..5 kHz"))

    # -- overall sensitivity, quasi-linear
    pk = {k: peak(fn[k]) for k in ("dob", "rdob1", "rdob2")}
    pk_db = {k: float(db(v[1])) for k, v in pk.items()}
    f_sc2, sc2_pk = peak(fn["S_c_nl"])
    f_snl, snl_pk = peak(fn["S_nl"])
    labels = {"dob": "linear DOB", "rdob1": "RDOB-1: Q -> Q1 CgLp Q2", "rdob2": "RDOB-2: C -> C CgLp"}
    figures.append((overall_sensitivity_figure(
        out_dir, "fig_piezo_overall_sensitivity.png", F,
        {f"{labels[k]}: peak {pk_db[k]:.2f} dB at {pk[k][0]:.0f} Hz": fn[k](F) for k in labels},
        "Piezo loop: overall sensitivity |S S_c| (CgLp by its DF)", "Hz", (-60, 10)),
                    "Overall sensitivity of the piezo loop for linear DOB, RDOB-1 and RDOB-2, quasi-linear "
                    "(CgLp describing functions)"))
    claims.append(Claim(
        "RDOB-1 lowers the overall sensitivity peak of the piezo loop (design intent, section 4; DF)", "",
        f"{pk_db['dob']:.2f} dB at {pk['dob'][0]:.0f} Hz -> {pk_db['rdob1']:.2f} dB at {pk['rdob1'][0]:.0f} Hz",
        verdict(pk_db["rdob1"] < pk_db["dob"]), "|1 - Q1 CgLp1_DF Q2| |S_c| against |1 - Q| |S_c|"))
    claims.append(Claim(
        "RDOB-2 phase lead 'reduces the sensitivity peak of S_c' (section 4; DF)", "",
        f"|S_c| peak {db(sc_pk):.2f} dB at {f_sc:.0f} Hz -> {db(sc2_pk):.2f} dB at {f_sc2:.0f} Hz",
        verdict(sc2_pk < sc_pk), "max of |1/(1 + P_nd C)| against |1/(1 + P_nd C CgLp2_DF)|"))
    claims.append(Claim(
        "... 'and hence reduces the overall sensitivity' (section 4; DF, piezo loop)", "",
        f"{pk_db['dob']:.2f} dB at {pk['dob'][0]:.0f} Hz -> {pk_db['rdob2']:.2f} dB at {pk['rdob2'][0]:.0f} Hz",
        verdict(pk_db["rdob2"] < pk_db["dob"]), "peak of |1 - Q| / |1 + P_nd C CgLp2_DF| against |1 - Q| |S_c|"))

    notes.append(
        f"Fig. fig:sensi: |S_c| has its global maximum {db(sc_pk):.2f} dB at {f_sc:.0f} Hz (towards the "
        f"Nyquist frequency; plant resonances at 600 Hz and 1 kHz) and, below 1 kHz, local maxima at {lo_text}; "
        f"neither is within +-{TOL_500:.0f} Hz of the paper's 'around 500 Hz'. The |1 - Q| peak "
        f"({db(s_pk):.2f} dB at {f_s:.0f} Hz) sits next to the {f_sc_lo:.0f} Hz local |S_c| peak; we read "
        "this as the paper's 'slight coincidence'.")
    notes.append(
        f"CgLp by its describing function (eq. eq:tf, left-division reading) at omega = 2 pi f, with the "
        f"discrete Q1, Q2 = z^-1 q2_advanced() = Q/Q1, Q_co and C_rest from components.model.designs. Config-1 DF gain "
        f"at 228 Hz is {cg1_db228:.2f} dB, so the nonlinear filter is {db(fn['Q_nl'](at228))[0]:.2f} dB there "
        f"(Q: {db(fn['Q'](at228))[0]:.2f} dB): the 'constant gain' is not 0 dB at w_q. |1 - Q1 CgLp Q2| peaks at "
        f"{db(snl_pk):.2f} dB ({f_snl:.0f} Hz) against |1 - Q|'s {db(s_pk):.2f} dB.")
    notes.append(
        "Q_co of RDOB-2 is C's own complex pole pair z^2 - 1.555 z + 0.789 (about 800 Hz) with unit DC gain "
        "(components.model.designs.controller_split), so Q_co C_rest = C and the nonlinear controller differs from C "
        f"exactly by the config-2 DF. Its gain is not 0 dB either ({g_lo:+.2f} dB at {f_sc_lo:.0f} Hz, "
        f"{g_pk:+.2f} dB at {f_sc:.0f} Hz): the quasi-linear |S_c| peak drops to {db(sc2_pk):.2f} dB "
        f"({f_sc2:.0f} Hz) but near the |1 - Q| peak, below the DF's lead onset ({f_lead0:.0f} Hz), the DF lags "
        f"({ph_lo:+.1f} deg at {f_sc_lo:.0f} Hz) and |S_c| rises, so the overall peak goes up.")
    notes.append("Frequency grid: 6001 log-spaced points from 1 Hz to 5 kHz; peaks refined by a bounded scalar "
                 "search between grid neighbours; phase crossings by brentq.")

    summary = {"piezo_design": {
        "sc_peak_hz": f_sc, "sc_peak_db": float(db(sc_pk)),
        "sc_local_peak_hz": f_sc_lo, "sc_local_peak_db": float(db(sc_lo)),
        "one_minus_q_peak_hz": f_s, "one_minus_q_peak_db": float(db(s_pk)),
        "q_minus90deg_hz": f_q90, "q_minus3db_hz": f_q3, "q1_minus3db_hz": f_q1_3,
        "cglp1_phase_228hz_deg": cg1_ph228, "cglp1_gain_228hz_db": cg1_db228,
        "q_phase_228hz_deg": q_ph228, "q_nl_phase_228hz_deg": qnl_ph228,
        "q_nl_phase_at_q_minus90_deg": qnl_ph_q90,
        "cglp2_phase_at_sc_peak_deg": ph_pk, "cglp2_gain_at_sc_peak_db": g_pk,
        "cglp2_phase_at_sc_local_peak_deg": ph_lo, "cglp2_gain_at_sc_local_peak_db": g_lo,
        "cglp2_phase_500hz_deg": ph_500, "cglp2_gain_500hz_db": g_500,
        "cglp2_phase_min_400_600hz_deg": float(band_ph.min()),
        "cglp2_phase_max_400_600hz_deg": float(band_ph.max()), "cglp2_lead_onset_hz": f_lead0,
        "q1_pole_pair_hz": q1_poles_hz, "q1_zero_pair_hz": q1_zeros_hz,
        "overall_peak_db_dob": pk_db["dob"], "overall_peak_db_rdob1": pk_db["rdob1"],
        "overall_peak_db_rdob2": pk_db["rdob2"],
        "overall_peak_hz_dob": pk["dob"][0], "overall_peak_hz_rdob1": pk["rdob1"][0],
        "overall_peak_hz_rdob2": pk["rdob2"][0],
        "sc_peak_db_rdob2": float(db(sc2_pk)), "sc_peak_hz_rdob2": f_sc2,
        "inner_peak_db_rdob1": float(db(snl_pk)), "inner_peak_hz_rdob1": f_snl,
    }}
    return Section("Piezo loop design in frequency (sections 5.3-5.6; Figs. fig:sensi, fig:QfiltersDF, "
                   "fig:controllerDF)", summary, claims, figures, notes)
