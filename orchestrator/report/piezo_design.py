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
from .common import NOT_COMPARABLE, Claim, Section, bode_axes, kernel_independent, plt, save, verdict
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


def compute(fn: Mapping[str, Response]) -> dict:
    """Every number of the section from the named responses (functions())."""
    c = {}
    c["f_sc"], c["sc_pk"] = peak(fn["S_c"])
    c["f_s"], c["s_pk"] = peak(fn["S"])
    c["f_dob"], c["dob_pk"] = peak(fn["dob"])
    c["sc_local"] = local_peaks(fn["S_c"], f_max=F_LOCAL_MAX)
    c["f_sc_lo"], c["sc_lo"] = min(c["sc_local"], key=lambda p: abs(np.log(p[0] / c["f_s"])))  # nearest |1-Q|'s
    c["f_q90"] = phase_crossing(fn["Q"], -90.0, 150.0, 300.0)
    c["f_q3"] = float(brentq(lambda f: db(fn["Q"](np.array([f])))[0] + 3.0, 100.0, 1000.0))
    c["f_q1_3"] = float(brentq(lambda f: db(fn["Q1"](np.array([f])))[0] + 3.0, 50.0, 2000.0))
    c["q1_poles_hz"], c["q1_zeros_hz"] = (float(np.mean(np.abs(np.log(np.roots(p)))) * FS / (2 * np.pi))
                                          for p in (paper.Q1_DEN, paper.Q1_NUM))
    c["q1_hf_db"] = float(db(fn["Q1"](np.array([FS / 2]))[0]))
    at228 = np.array([228.0])
    cg1_228 = cglp1_df(at228)[0]
    c["q_ph228"] = float(np.degrees(np.angle(fn["Q"](at228)[0])))
    c["qnl_ph228"] = float(np.degrees(np.angle(fn["Q_nl"](at228)[0])))
    c["qnl_ph_q90"] = float(np.degrees(np.angle(fn["Q_nl"](np.array([c["f_q90"]]))[0])))
    c["cg1_ph228"], c["cg1_db228"] = float(np.degrees(np.angle(cg1_228))), float(db(cg1_228))
    c["qnl_db228"], c["q_db228"] = db(fn["Q_nl"](at228))[0], db(fn["Q"](at228))[0]
    for key, f in (("pk", c["f_sc"]), ("lo", c["f_sc_lo"]), ("500", 500.0)):
        d = cglp2_df(np.array([f]))[0]       # C_nl / C = CgLp_DF exactly (C = Q_co C_rest)
        c[f"ph_{key}"], c[f"g_{key}"] = float(np.degrees(np.angle(d))), float(db(d))
    c["band_ph"] = np.degrees(np.angle(cglp2_df(np.linspace(500.0 - TOL_500, 500.0 + TOL_500, 201))))
    c["f_lead0"] = float(brentq(lambda f: np.degrees(np.angle(cglp2_df(np.array([f]))[0])), 300.0, 700.0))
    c["pk"] = {k: peak(fn[k]) for k in ("dob", "rdob1", "rdob2")}
    c["pk_db"] = {k: float(db(v[1])) for k, v in c["pk"].items()}
    c["f_sc2"], c["sc2_pk"] = peak(fn["S_c_nl"])
    c["f_snl"], c["snl_pk"] = peak(fn["S_nl"])
    return c


def sensi_claims(c: dict, fn: Mapping[str, Response]) -> list[Claim]:
    """Fig. fig:sensi and the Q filters' corners (section 5.4, eq. Qfilter)."""
    near500 = abs(c["f_sc"] - 500.0) <= TOL_500
    lo_text = ", ".join(f"{f:.0f} Hz ({db(v):.2f} dB)" for f, v in c["sc_local"])
    ratio = c["f_sc_lo"] / c["f_s"]
    coincide = (1 / 1.5 < ratio < 1.5) and c["dob_pk"] > c["s_pk"] and abs(fn["S_c"](np.array([c["f_s"]])))[0] > 1.0
    return [Claim(
        "Peak of the outer-loop sensitivity S_c 'around 500 Hz' (section 5.4, Fig. fig:sensi)", "~500 Hz",
        f"global |S_c| peak {db(c['sc_pk']):.2f} dB at {c['f_sc']:.0f} Hz; local maxima below 1 kHz: {lo_text}",
        verdict(near500 or any(abs(f - 500.0) <= TOL_500 for f, _ in c["sc_local"])),
        f"tolerance +-{TOL_500:.0f} Hz on either the global peak or a local maximum below 1 kHz"), Claim(
        "Q designed at the maximum bandwidth 'with the peaks of sensitivity slightly coinciding' (Fig. fig:sensi)",
        "", f"|1-Q| peak {db(c['s_pk']):.2f} dB at {c['f_s']:.0f} Hz; |S_c| local peak {db(c['sc_lo']):.2f} dB at "
            f"{c['f_sc_lo']:.0f} Hz; |S S_c| peak {db(c['dob_pk']):.2f} dB at {c['f_dob']:.0f} Hz",
        verdict(coincide),
        "criterion: an |S_c| local peak within a factor 1.5 of the |1-Q| peak, |S_c| > 1 there, and the "
        "overall peak above the |1-Q| peak"), Claim(
        "Q corner frequency (phase -90 deg) approximately 228 Hz (section 5.4)", "228 Hz",
        f"{c['f_q90']:.1f} Hz (|Q| = -3 dB at {c['f_q3']:.0f} Hz)", verdict(abs(c["f_q90"] - 228.0) <= TOL_228),
        f"phase of Q(e^jwTs) = -90 deg by brentq; tolerance +-{TOL_228:.0f} Hz"), Claim(
        "Q1 noise pre-filter 'with corner frequency of 250 Hz' (eq. Qfilter)", "250 Hz",
        f"|Q1| = -3 dB at {c['f_q1_3']:.0f} Hz; pole pair omega_n {c['q1_poles_hz']:.0f} Hz, zero pair omega_n "
        f"{c['q1_zeros_hz']:.1f} Hz; |Q1| = {c['q1_hf_db']:.1f} dB at 5 kHz",
        NOT_COMPARABLE,
        "Q1 is a biproper shelf, not a low-pass with one corner: the printed 250 Hz matches its zero pair, "
        "its -3 dB point is lower")]


def lead_claims(c: dict) -> list[Claim]:
    """Figs. fig:QfiltersDF and fig:controllerDF: the two CgLps' phase where the paper places it."""
    band_ph = c["band_ph"]
    return [Claim(
        "Config-1 CgLp compensates 'almost 79 deg' of phase at omega_q (section 5.4)", "~79 deg",
        f"{c['cg1_ph228']:.2f} deg at 228 Hz (DF gain {c['cg1_db228']:.2f} dB)",
        verdict(abs(c["cg1_ph228"] - 79.0) <= TOL_DEG), f"describing function at 2 pi 228 rad/s; +-{TOL_DEG:g} deg"),
        Claim(
        "... 'resulting in just 11 deg phase lag' of Q1 CgLp Q2 at omega_q instead of 90 (Fig. fig:QfiltersDF)",
        "-11 deg", f"{c['qnl_ph228']:.2f} deg at 228 Hz (Q: {c['q_ph228']:.2f} deg); {c['qnl_ph_q90']:.2f} deg at "
                   f"{c['f_q90']:.1f} Hz",
        verdict(abs(c["qnl_ph228"] + 11.0) <= TOL_DEG),
        f"phase of Q1(e^jwTs) CgLp_DF(w) Q2(e^jwTs) with Q2 = z^-1 q2_advanced = Q/Q1; +-{TOL_DEG:g} deg"), Claim(
        "RDOB-2 controller: phase increase in the region of the sensitivity peak, read as the paper's "
        "'around 500 Hz' (Fig. fig:controllerDF, section 5.4)", "phase lead ~500 Hz",
        f"{band_ph.min():+.1f} .. {band_ph.max():+.1f} deg over {500 - TOL_500:.0f}-{500 + TOL_500:.0f} Hz "
        f"({c['ph_500']:+.1f} deg / {c['g_500']:+.2f} dB at 500 Hz); lead only above {c['f_lead0']:.0f} Hz; "
        f"{c['ph_lo']:+.1f} deg / {c['g_lo']:+.2f} dB at the {c['f_sc_lo']:.0f} Hz local |S_c| peak",
        verdict(band_ph.min() > 0.0),
        "phase of Q_co CgLp C_rest relative to C (= the config-2 DF, since C = Q_co C_rest) must be a lead "
        "across 500 +- 100 Hz"), Claim(
        "RDOB-2 controller: phase increase at the computed |S_c| peak (Fig. fig:controllerDF)", "",
        f"{c['ph_pk']:+.1f} deg / {c['g_pk']:+.2f} dB at the {c['f_sc']:.0f} Hz global |S_c| peak",
        verdict(c["ph_pk"] > 0.0), "same ratio, at the global maximum of |S_c| over 1 Hz..5 kHz")]


def overall_claims(c: dict) -> list[Claim]:
    """The quasi-linear (DF) overall sensitivity of the piezo loop with each RDOB (section 4's intent)."""
    pk, pk_db = c["pk"], c["pk_db"]
    return [Claim(
        "RDOB-1 lowers the overall sensitivity peak of the piezo loop (design intent, section 4; DF)", "",
        f"{pk_db['dob']:.2f} dB at {pk['dob'][0]:.0f} Hz -> {pk_db['rdob1']:.2f} dB at {pk['rdob1'][0]:.0f} Hz",
        verdict(pk_db["rdob1"] < pk_db["dob"]), "|1 - Q1 CgLp1_DF Q2| |S_c| against |1 - Q| |S_c|"), Claim(
        "RDOB-2 phase lead 'reduces the sensitivity peak of S_c' (section 4; DF)", "",
        f"|S_c| peak {db(c['sc_pk']):.2f} dB at {c['f_sc']:.0f} Hz -> {db(c['sc2_pk']):.2f} dB at "
        f"{c['f_sc2']:.0f} Hz",
        verdict(c["sc2_pk"] < c["sc_pk"]), "max of |1/(1 + P_nd C)| against |1/(1 + P_nd C CgLp2_DF)|"), Claim(
        "... 'and hence reduces the overall sensitivity' (section 4; DF, piezo loop)", "",
        f"{pk_db['dob']:.2f} dB at {pk['dob'][0]:.0f} Hz -> {pk_db['rdob2']:.2f} dB at {pk['rdob2'][0]:.0f} Hz",
        verdict(pk_db["rdob2"] < pk_db["dob"]), "peak of |1 - Q| / |1 + P_nd C CgLp2_DF| against |1 - Q| |S_c|")]


def _bode_pair(title: str, curves: tuple, out_dir: Path, name: str, marks: tuple = (), ylim=None) -> str:
    """Magnitude and phase of (response on F, legend) pairs, vertical lines at ``marks`` [(f, style)]."""
    fig, mag, ph = bode_axes(title)
    for H, label in curves:
        mag.plot(F, db(H), label=label)
        ph.plot(F, deg(H), label=label)
    for ax in (mag, ph):
        for f, ls in marks:
            ax.axvline(f, c="grey", ls=ls, lw=0.8)
    if ylim:
        mag.set_ylim(*ylim)
    for ax in (mag, ph):
        ax.legend()
    return save(fig, out_dir, name)


def figures(c: dict, fn: Mapping[str, Response], out_dir: Path) -> list[tuple[str, str]]:
    S, S_c = fn["S"](F), fn["S_c"](F)
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(F, db(S), label="|S| = |1 - Q| (inner, DOB)")
    ax.plot(F, db(S_c), label="|S_c| = |1/(1 + P_nd C)| (outer)")
    ax.plot(F, db(S * S_c), "k", lw=1.6, label="|S S_c| (overall)")
    ax.axhline(0.0, c="grey", lw=0.8, ls=":")
    ax.set_ylim(-60, 10)
    _mag_axes(ax, "Piezo loop: inner and outer sensitivities (Ts = 1e-4 s)")
    labels = {"dob": "linear DOB", "rdob1": "RDOB-1: Q -> Q1 CgLp Q2", "rdob2": "RDOB-2: C -> C CgLp"}
    return [
        (save(fig, out_dir, "fig_sensi.png"),
         "Fig. fig:sensi: |1 - Q|, |S_c| and |S S_c| of the piezo loop (discrete, fs = 10 kHz)"),
        (_bode_pair("Linear Q vs RDOB-1 nonlinear filter Q1 CgLp Q2 (CgLp config-1 by its DF)",
                    ((fn["Q"](F), "Q (eq. Q-filter)"), (fn["Q_nl"](F), "Q1 CgLp Q2 (eq. DOB1Qfilter, DF)")),
                    out_dir, "fig_QfiltersDF.png", ylim=(-80, 10)),
         "Fig. fig:QfiltersDF: Q against Q1 CgLp Q2, config-1 CgLp (omega_r = 2pi 100, "
         "omega_f = 2pi 5000, zeta_r = 0.7) by its describing function"),
        (_bode_pair("H-infinity C vs RDOB-2 nonlinear controller Q_co CgLp C_rest (config-2 DF)",
                    ((fn["C"](F), "C (eq. eq_controller1)"), (fn["C_nl"](F), "Q_co CgLp C_rest (DF)")),
                    out_dir, "fig_controllerDF.png", marks=((c["f_sc"], ":"), (c["f_sc_lo"], "--"))),
         "Fig. fig:controllerDF: C against Q_co CgLp C_rest, config-2 CgLp (omega_r = 2pi 700, "
         "omega_f = 2pi 5000, zeta_r = 0.7) by its DF; dotted: global |S_c| peak, dashed: its "
         "low-frequency local peak"),
        (overall_sensitivity_figure(
            out_dir, "fig_piezo_overall_sensitivity.png", F,
            {f"{labels[k]}: peak {c['pk_db'][k]:.2f} dB at {c['pk'][k][0]:.0f} Hz": fn[k](F) for k in labels},
            "Piezo loop: overall sensitivity |S S_c| (CgLp by its DF)", "Hz", (-60, 10)),
         "Overall sensitivity of the piezo loop for linear DOB, RDOB-1 and RDOB-2, quasi-linear "
         "(CgLp describing functions)")]


def notes(c: dict) -> list[str]:
    lo_text = ", ".join(f"{f:.0f} Hz ({db(v):.2f} dB)" for f, v in c["sc_local"])
    return [
        f"Fig. fig:sensi: |S_c| has its global maximum {db(c['sc_pk']):.2f} dB at {c['f_sc']:.0f} Hz (towards the "
        f"Nyquist frequency; plant resonances at 600 Hz and 1 kHz) and, below 1 kHz, local maxima at {lo_text}; "
        f"neither is within +-{TOL_500:.0f} Hz of the paper's 'around 500 Hz'. The |1 - Q| peak "
        f"({db(c['s_pk']):.2f} dB at {c['f_s']:.0f} Hz) sits next to the {c['f_sc_lo']:.0f} Hz local |S_c| peak; "
        "we read this as the paper's 'slight coincidence'.",
        f"CgLp by its describing function (eq. eq:tf, left-division reading) at omega = 2 pi f, with the "
        f"discrete Q1, Q2 = z^-1 q2_advanced() = Q/Q1, Q_co and C_rest from components.model.designs. Config-1 DF "
        f"gain at 228 Hz is {c['cg1_db228']:.2f} dB, so the nonlinear filter is {c['qnl_db228']:.2f} dB there "
        f"(Q: {c['q_db228']:.2f} dB): the 'constant gain' is not 0 dB at w_q. |1 - Q1 CgLp Q2| peaks at "
        f"{db(c['snl_pk']):.2f} dB ({c['f_snl']:.0f} Hz) against |1 - Q|'s {db(c['s_pk']):.2f} dB.",
        "Q_co of RDOB-2 is C's own complex pole pair z^2 - 1.555 z + 0.789 (about 800 Hz) with unit DC gain "
        "(components.model.designs.controller_split), so Q_co C_rest = C and the nonlinear controller differs from "
        f"C exactly by the config-2 DF. Its gain is not 0 dB either ({c['g_lo']:+.2f} dB at {c['f_sc_lo']:.0f} Hz, "
        f"{c['g_pk']:+.2f} dB at {c['f_sc']:.0f} Hz): the quasi-linear |S_c| peak drops to {db(c['sc2_pk']):.2f} dB "
        f"({c['f_sc2']:.0f} Hz) but near the |1 - Q| peak, below the DF's lead onset ({c['f_lead0']:.0f} Hz), the "
        f"DF lags ({c['ph_lo']:+.1f} deg at {c['f_sc_lo']:.0f} Hz) and |S_c| rises, so the overall peak goes up.",
        "Frequency grid: 6001 log-spaced points from 1 Hz to 5 kHz; peaks refined by a bounded scalar "
        "search between grid neighbours; phase crossings by brentq."]


SUMMARY = {   # summary.json key -> (the computed number's key in compute(), in dB of a magnitude)
    "sc_peak_hz": "f_sc", "sc_peak_db": "db:sc_pk", "sc_local_peak_hz": "f_sc_lo", "sc_local_peak_db": "db:sc_lo",
    "one_minus_q_peak_hz": "f_s", "one_minus_q_peak_db": "db:s_pk",
    "q_minus90deg_hz": "f_q90", "q_minus3db_hz": "f_q3", "q1_minus3db_hz": "f_q1_3",
    "cglp1_phase_228hz_deg": "cg1_ph228", "cglp1_gain_228hz_db": "cg1_db228",
    "q_phase_228hz_deg": "q_ph228", "q_nl_phase_228hz_deg": "qnl_ph228", "q_nl_phase_at_q_minus90_deg": "qnl_ph_q90",
    "cglp2_phase_at_sc_peak_deg": "ph_pk", "cglp2_gain_at_sc_peak_db": "g_pk",
    "cglp2_phase_at_sc_local_peak_deg": "ph_lo", "cglp2_gain_at_sc_local_peak_db": "g_lo",
    "cglp2_phase_500hz_deg": "ph_500", "cglp2_gain_500hz_db": "g_500",
    "cglp2_phase_min_400_600hz_deg": "min:band_ph", "cglp2_phase_max_400_600hz_deg": "max:band_ph",
    "cglp2_lead_onset_hz": "f_lead0", "q1_pole_pair_hz": "q1_poles_hz", "q1_zero_pair_hz": "q1_zeros_hz",
}


CGLP_PEAK_LOCATIONS = ("overall_peak_hz_rdob1", "overall_peak_hz_rdob2", "inner_peak_hz_rdob1")
"""Where a refined maximum of a loop with the CgLp's describing function sits (common.PEAK_DIGITS);
the other peaks are of linear filters, solved without BLAS, and keep all their digits."""


def summary(c: dict) -> dict:
    ops = {"db": lambda x: float(db(x)), "min": lambda x: float(x.min()), "max": lambda x: float(x.max())}
    out = {}
    for name, key in SUMMARY.items():
        op, _, key = key.rpartition(":")
        out[name] = ops[op](c[key]) if op else c[key]
    out |= {f"overall_peak_db_{k}": c["pk_db"][k] for k in ("dob", "rdob1", "rdob2")}
    out |= {f"overall_peak_hz_{k}": c["pk"][k][0] for k in ("dob", "rdob1", "rdob2")}
    out |= {"sc_peak_db_rdob2": float(db(c["sc2_pk"])), "sc_peak_hz_rdob2": c["f_sc2"],
            "inner_peak_db_rdob1": float(db(c["snl_pk"])), "inner_peak_hz_rdob1": c["f_snl"]}
    return kernel_independent({"piezo_design": out}, peaks=CGLP_PEAK_LOCATIONS)


def section(out_dir: Path) -> Section:
    fn = functions()
    c = compute(fn)
    claims = sensi_claims(c, fn) + lead_claims(c) + overall_claims(c)
    return Section("Piezo loop design in frequency (sections 5.3-5.6; Figs. fig:sensi, fig:QfiltersDF, "
                   "fig:controllerDF)", summary(c), claims, figures(c, fn, out_dir), notes(c))
