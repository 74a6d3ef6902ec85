"""The introductory example of the paper (section 2.2 and section 4, Figs.
fig:Example_1 and fig:Example_4): a second-order plant, a series PID, a
second-order Q, and the overall sensitivity S*S_c for the linear DOB and
the two RDOB configurations, CgLp taken by its describing function.

Continuous time, frequency in rad/s as in the paper's example. With
P = P_n the inner sensitivity is S = 1 - Q (1 - Q1 CgLp Q2 for RDOB-1) and
the outer one S_c = 1/(1 + P_n C) (1/(1 + P_n C CgLp) for RDOB-2, whose
controller Q_co CgLp C' with C = C' Q_co has the loop gain P_n C CgLp).
"""
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from components.model import paper, describing
from components.model.cglp import cglp_matrices

from .common import Claim, Section, kernel_independent, plt, save, verdict
from .frequency import cached, db, magnitude_axes, overall_sensitivity_figure, peak

# eqs. eq_pn, eq_c, eq_q and the text around Fig. fig:Example_1 [rad/s]
W_P, W_I, W_1, W_2, W_F, W_Q = 1e3, 1e3, 3333.0, 3e4, 1e5, 1e4
K_PRINTED = 33.6
ZETA_R = 1.0                       # section 4: zeta_r = 1 for both configurations
ALPHA = paper.CGLP_ALPHA           # 1.25
OMEGA_F_RATIO = 100.0              # our choice: omega_f = 100 omega_r (both configurations)
RATIOS = (10.0, 100.0, 1000.0)     # omega_f / omega_r for the sensitivity note
W = np.logspace(1, 7, 12001)       # 2000 points per decade, 1e1..1e7 rad/s


def p_n(w: ArrayLike) -> np.ndarray | complex:
    """P_n(jw), eq. eq_pn."""
    s = 1j * np.asarray(w, float)
    return 1.0 / ((s / W_P) ** 2 + 2.0 * s / W_P + 1.0)


def pid(w: ArrayLike, K: float) -> np.ndarray | complex:
    """C(jw), eq. eq_c (series PID with a low-pass at w_f)."""
    s = 1j * np.asarray(w, float)
    return K * ((s / W_I + 1.0) / s) * ((s / W_1 + 1.0) / (s / W_2 + 1.0)) / (s / W_F + 1.0)


def q(w: ArrayLike) -> np.ndarray | complex:
    """Q(jw), eq. eq_q."""
    s = 1j * np.asarray(w, float)
    return 1.0 / ((s / W_Q) ** 2 + 2.0 * s / W_Q + 1.0)


def q1(w: ArrayLike) -> np.ndarray | complex:
    """Q1(jw) = Q2(jw) = 1/(s/w_q + 1): Q split into two first-order filters (RDOB-1)."""
    s = 1j * np.asarray(w, float)
    return 1.0 / (s / W_Q + 1.0)


def cglp_df(w: ArrayLike, omega_r: float, omega_f: float, zeta_r: float = ZETA_R,
            alpha: float = ALPHA) -> np.ndarray:
    """Describing function (eq. eq:tf) of CgLp (eq. Arhocglp, full reset)."""
    return _cglp_df(w, omega_r, omega_f, zeta_r, alpha)


@cached
def _cglp_df(w, omega_r, omega_f, zeta_r, alpha):
    A, B, C, D, A_rho = cglp_matrices(omega_r, zeta_r, omega_f, alpha)
    return describing.describing_function(w, A, B, C, D, A_rho)[0]


def loop(w: ArrayLike, K: float) -> np.ndarray | complex:
    return p_n(w) * pid(w, K)


def crossover(K: float) -> float:
    """The (single) frequency where |P_n C| = 1 [rad/s]."""
    return float(np.exp(brentq(lambda lw: np.log(abs(loop(np.exp(lw), K))), np.log(1e-1), np.log(1e8),
                               xtol=1e-14, rtol=1e-14)))


def phase_margin(K: float) -> float:
    w_c = crossover(K)
    return float(180.0 + np.degrees(np.angle(loop(w_c, K))))


def gain_for_crossover(w_c: float) -> float:
    """K with |P_n(j w_c) C(j w_c)| = 1, by brentq on log K."""
    return float(np.exp(brentq(lambda lk: np.log(abs(loop(w_c, np.exp(lk)))), np.log(1e-3), np.log(1e8),
                               xtol=1e-14, rtol=1e-14)))


def overall(w: ArrayLike, K: float, kind: str, ratio: float = OMEGA_F_RATIO) -> tuple[np.ndarray, np.ndarray]:
    """(S, S_c) at w for kind 'dob', 'rdob1' or 'rdob2' (P = P_n, CgLp by its DF)."""
    w = np.atleast_1d(np.asarray(w, float))
    L = loop(w, K)
    if kind == "dob":
        return 1.0 - q(w), 1.0 / (1.0 + L)
    if kind == "rdob1":          # Q -> Q1 CgLp Q2, omega_r = omega_q
        return 1.0 - q1(w) * cglp_df(w, W_Q, ratio * W_Q) * q1(w), 1.0 / (1.0 + L)
    if kind == "rdob2":          # C -> Q_co CgLp C' = C CgLp, omega_r = omega_p
        return 1.0 - q(w), 1.0 / (1.0 + L * cglp_df(w, W_P, ratio * W_P))
    raise ValueError(kind)


def _ssc(K, kind, ratio=OMEGA_F_RATIO):
    def fun(w: ArrayLike) -> np.ndarray:
        S, S_c = overall(w, K, kind, ratio)
        return S * S_c
    return fun


def _axes(ax, title):
    magnitude_axes(ax, title, "rad/s")


def compute() -> dict:
    """Every number of the section: the PID gains and crossovers, the peaks of |S|, |S_c| and |S S_c|
    of the three loops, their sensitivity to omega_f and RDOB-2's quasi-linear margin."""
    K = gain_for_crossover(W_Q)              # bandwidth 1e4 rad/s
    c = {"K": K, "wc_printed": crossover(K_PRINTED), "pm_printed": phase_margin(K_PRINTED),
         "wc": crossover(K), "pm": phase_margin(K), "wc_e3": crossover(K_PRINTED * 1e3)}
    c["S"], c["S_c"] = overall(W, K, "dob")
    c["w_sc"], c["sc_peak"] = peak(lambda w: overall(w, K, "dob")[1], W)
    c["w_s"], c["s_peak"] = peak(lambda w: overall(w, K, "dob")[0], W)
    c["peaks"] = {kind: peak(_ssc(K, kind), W) for kind in ("dob", "rdob1", "rdob2")}
    c["curves"] = {kind: np.abs(np.prod(overall(W, K, kind), axis=0)) for kind in ("dob", "rdob1", "rdob2")}
    c["peak_db"] = {kind: float(db(v[1])) for kind, v in c["peaks"].items()}
    below = np.where(np.abs(c["S_c"]) < 1.0)[0]
    c["sc_onset"] = float(W[below[-1] + 1])       # |S_c| >= 1 for all w above this
    c["s_onset"] = float(W[np.where(np.abs(c["S"]) < 1.0)[0][-1] + 1])
    c["by_ratio"] = {kind: {f"{r:g}": float(db(peak(_ssc(K, kind, r), W)[1])) for r in RATIOS}
                     for kind in ("rdob1", "rdob2")}
    # quasi-linear margin of the RDOB-2 loop (P_n C CgLp_DF)
    L2 = lambda w: loop(w, K) * cglp_df(w, W_P, OMEGA_F_RATIO * W_P)   # noqa: E731
    c["wc2"] = float(np.exp(brentq(lambda lw: np.log(abs(L2(np.exp(lw))[0])), np.log(3e3), np.log(1e5))))
    c["pm2"] = float(180.0 + np.degrees(np.angle(L2(c["wc2"])[0])))
    return c


def gain_claim(c: dict) -> Claim:
    K = c["K"]
    return Claim(
        "PID of eq. eq_c with K = 33.6 gives a bandwidth of about 1e4 rad/s (section 2.2)",
        "K = 33.6, ~1e4 rad/s (1.59 kHz)",
        f"K = 33.6: crossover {c['wc_printed']:.4g} rad/s (PM {c['pm_printed']:.1f} deg); "
        f"1e4 rad/s needs K = {K:.5g} (PM {c['pm']:.1f} deg)",
        verdict(abs(np.log10(c["wc_printed"] / 1e4)) < np.log10(1.2)),
        f"|P_n C| = 1 by brentq; K/w_i = {K / W_I:.4g} ~ 33.6, so the printed number fits C written as "
        f"K'(s + w_i)/s; we use K = {K:.5g} for everything below")


def dob_claims(c: dict) -> list[Claim]:
    """Fig. fig:Example_1: where |S_c| exceeds 1, and the coinciding peaks of the linear DOB."""
    sc_onset, sc_peak, s_peak, w_sc, w_s = c["sc_onset"], c["sc_peak"], c["s_peak"], c["w_sc"], c["w_s"]
    ratio_peaks = w_sc / w_s
    coincide = (1 / 2 < ratio_peaks < 2) and c["peaks"]["dob"][1] > max(sc_peak, s_peak)
    return [Claim(
        "|S_c| >= 1 for all frequencies greater than 1 kHz (Fig. fig:Example_1)", "1 kHz (6.28e3 rad/s)",
        f"|S_c| >= 1 above {sc_onset:.4g} rad/s = {sc_onset / (2 * np.pi):.0f} Hz",
        verdict(sc_onset <= 2 * np.pi * 1e3),
        f"read literally: between 1 kHz and {sc_onset / (2 * np.pi):.0f} Hz |S_c| is still below 1 "
        "(with K for 1e4 rad/s)"), Claim(
        "Linear DOB: the |S_c| and |1 - Q| peaks coincide and raise the overall peak (Fig. fig:Example_1)", "",
        f"|S_c| peak {db(sc_peak):.2f} dB at {w_sc:.4g} rad/s, |1-Q| peak {db(s_peak):.2f} dB at "
        f"{w_s:.4g} rad/s (ratio {ratio_peaks:.2f}); |S S_c| peak {c['peak_db']['dob']:.2f} dB at "
        f"{c['peaks']['dob'][0]:.4g} rad/s",
        verdict(coincide),
        "criterion: peak frequencies within a factor 2 and the overall peak above both individual peaks")]


def rdob_claims(c: dict) -> list[Claim]:
    """Fig. fig:Example_4: the RDOBs' overall sensitivity peaks against the linear DOB's."""
    peak_db = c["peak_db"]
    w_r2, max_r2 = c["peaks"]["rdob2"]
    return [Claim(
        "RDOB-1 lowers the overall sensitivity peak compared with the linear DOB (Fig. fig:Example_4)", "",
        f"{peak_db['dob']:.2f} dB -> {peak_db['rdob1']:.2f} dB",
        verdict(peak_db["rdob1"] < peak_db["dob"]),
        f"CgLp by its DF, omega_r = w_q, zeta_r = 1, alpha = 1.25, omega_f = {OMEGA_F_RATIO:g} omega_r"), Claim(
        "RDOB-2: |S x S_c| <= 1 for all frequencies (Fig. fig:Example_4)", "<= 1 (0 dB)",
        f"max |S S_c| = {max_r2:.4f} ({peak_db['rdob2']:.2f} dB) at {w_r2:.4g} rad/s",
        verdict(max_r2 <= 1.0),
        f"|1 - Q| > 1 for all w > {c['s_onset']:.3g} rad/s and |S_c| -> 1, so the product only stays below 1 "
        f"where |S_c| < 1/|1-Q|; omega_f = {OMEGA_F_RATIO:g} omega_p = 1e5 rad/s (on a dB plot spanning "
        f"~90 dB the excess is hard to see)"), Claim(
        "RDOB-2 performs even better than RDOB-1 (lower overall peak, Fig. fig:Example_4)", "",
        f"{peak_db['rdob1']:.2f} dB (RDOB-1) vs {peak_db['rdob2']:.2f} dB (RDOB-2)",
        verdict(peak_db["rdob2"] < peak_db["rdob1"]), "same omega_f / omega_r = 100 for both")]


def figures(c: dict, out_dir: Path) -> list[tuple[str, str]]:
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    ax.plot(W, db(c["S_c"]), label="|S_c| = |1/(1 + P_n C)|")
    ax.plot(W, db(c["S"]), label="|S| = |1 - Q|")
    ax.plot(W, db(c["curves"]["dob"]), "k", lw=1.8, label="|S S_c| (linear DOB)")
    ax.axhline(0.0, c="grey", lw=0.8, ls=":")
    ax.set_ylim(-80, 10)
    _axes(ax, f"Introductory example, linear DOB (K = {c['K']:.4g}, w_q = 1e4 rad/s)")
    labels = {"dob": "linear DOB", "rdob1": "RDOB config-1 (Q1 CgLp Q2, DF)", "rdob2": "RDOB config-2 (C CgLp, DF)"}
    return [(save(fig, out_dir, "fig_Example_1.png"),
             "Fig. fig:Example_1: |S_c|, |1 - Q| and the overall |S S_c| with the linear DOB "
             "(frequency in rad/s)"),
            (overall_sensitivity_figure(
                out_dir, "fig_Example_4.png", W,
                {f"{labels[k]}: peak {c['peak_db'][k]:.2f} dB": c["curves"][k] for k in labels},
                "Introductory example: overall sensitivity |S S_c|", "rad/s", (-80, 10)),
             "Fig. fig:Example_4: overall sensitivity |S S_c| for linear DOB, RDOB-1 and RDOB-2 "
             "(CgLp by its describing function, omega_f = 100 omega_r; frequency in rad/s)")]


def notes(c: dict) -> list[str]:
    K, by_ratio = c["K"], c["by_ratio"]
    return [
        f"PID gain: the printed K = 33.6 puts the crossover of P_n C at {c['wc_printed']:.4g} rad/s (phase margin "
        f"{c['pm_printed']:.1f} deg), not at the stated ~1e4 rad/s: with the integrator written K (s/w_i + 1)/s the "
        f"low-frequency loop gain is K/s. Crossover at 1e4 rad/s needs K = {K:.5g} (brentq on log K; phase "
        f"margin {c['pm']:.1f} deg), i.e. K/w_i = {K / W_I:.4g}: the printed 33.6 matches the gain of the same PID "
        f"written as K'(s + w_i)/s (K = 33.6e3 gives crossover {c['wc_e3']:.4g} rad/s). Everything below uses "
        f"K = {K:.5g}.",
        "CgLp in this example is its describing function (eq. eq:tf, full reset of the SORE states), "
        f"zeta_r = 1, alpha = {ALPHA}. RDOB-1: Q split into Q1 = Q2 = 1/(s/w_q + 1), omega_r = w_q = 1e4 rad/s. "
        "RDOB-2: omega_r = w_p = 1e3 rad/s, Q_co = the PID's own 1/(s/w_f + 1), so the loop gain is "
        "P_n C CgLp. The paper leaves the CgLp's omega_f open here; we choose omega_f = 100 omega_r for both "
        "(Fig. fig:CgLp's ratio; for RDOB-2 this is 1e5 rad/s = the PID's w_f, 'w_f >> w_p').",
        "Sensitivity of the overall peak to that choice (omega_f / omega_r = 10, 100, 1000): RDOB-1 "
        + ", ".join(f"{v:.2f}" for v in by_ratio["rdob1"].values()) + " dB; RDOB-2 "
        + ", ".join(f"{v:.2f}" for v in by_ratio["rdob2"].values())
        + f" dB (linear DOB {c['peak_db']['dob']:.2f} dB). RDOB-2's |S S_c| stays above 0 dB for every ratio; its "
        f"maximum sits at high frequency, where |1 - Q| > 1 (all w > {c['s_onset']:.3g} rad/s) and |S_c| is close "
        f"to 1. Quasi-linear RDOB-2 loop P_n C CgLp_DF: crossover {c['wc2']:.4g} rad/s, phase margin "
        f"{c['pm2']:.1f} deg (linear {c['pm']:.1f} deg).",
        "Peaks: maximum over 1e1..1e7 rad/s on a 2000-per-decade log grid, refined by a bounded "
        "scalar search between the grid neighbours of the maximum."]


PEAK_LOCATIONS = ("peak_rad_s",)
"""Where the loops' refined maxima sit, the RDOBs' through the CgLp's describing function
(common.PEAK_DIGITS); S_c's and 1 - Q's are of linear filters and keep all their digits."""


def summary(c: dict) -> dict:
    return kernel_independent({"intro_example": {
        "K": c["K"], "crossover_rad_s": c["wc"], "peak_db": c["peak_db"],
        "K_printed": K_PRINTED, "crossover_printed_K_rad_s": c["wc_printed"],
        "phase_margin_deg": c["pm"], "phase_margin_printed_K_deg": c["pm_printed"],
        "crossover_K_33_6e3_rad_s": c["wc_e3"],
        "peak_rad_s": {kind: v[0] for kind, v in c["peaks"].items()},
        "rdob2_max_abs_SSc": c["peaks"]["rdob2"][1],
        "sc_peak_db": float(db(c["sc_peak"])), "sc_peak_rad_s": c["w_sc"],
        "one_minus_q_peak_db": float(db(c["s_peak"])), "one_minus_q_peak_rad_s": c["w_s"],
        "sc_at_least_one_above_rad_s": c["sc_onset"],
        "omega_f_choice": {"rdob1_rad_s": OMEGA_F_RATIO * W_Q, "rdob2_rad_s": OMEGA_F_RATIO * W_P,
                           "ratio_to_omega_r": OMEGA_F_RATIO},
        "peak_db_vs_omega_f_ratio": c["by_ratio"],
        "rdob2_quasilinear_crossover_rad_s": c["wc2"], "rdob2_quasilinear_phase_margin_deg": c["pm2"],
    }}, peaks=PEAK_LOCATIONS)


def section(out_dir: Path) -> Section:
    c = compute()
    claims = [gain_claim(c)] + dob_claims(c) + rdob_claims(c)
    return Section("Introductory example (sections 2.2 and 4; Figs. fig:Example_1, fig:Example_4)",
                   summary(c), claims, figures(c, out_dir), notes(c))
