"""Stability of RDOB-1 and RDOB-2 by the paper's sinusoidal-input test.

Paper section 3.3, eq. resetstab (Guo et al. 2009): a loop with a reset
element, driven by sin(omega t), has a globally asymptotically stable
periodic solution iff its base linear system is stable and

    |lambda(A_rho e^{A pi/omega})| < 1   for every omega > 0,

A the closed-loop state matrix, A_rho diagonal with 0 (gamma for a partial
reset) on the reset states and 1 elsewhere. Section 4.3 assembles A for
RDOB-1 (eq. A_2) and RDOB-2 (eq. A_3); section 5 plots max |lambda|
(Fig. fig:stabplots) and states "The eigenvalues satisfy the stability
condition".

Here A is built from what this project implements (components.model.designs),
with a small generic interconnection of SISO state-space blocks, twice:

* continuous time: the plant P_n(s) itself, the CgLp of eq. Arhocglp
  (components.model.cglp.cglp_matrices) and, for the discrete filters (C, Q_co,
  C_rest, Q P_nd^-1, -Q, Q1 z^-1 P_nd^-1, -Q1 z^-1, Q2' = z Q/Q1), their
  bilinear (Tustin) equivalents. Tustin is used because it is the exact
  inverse of a substitution (s = (2/T)(z-1)/(z+1)): it maps the unit disc
  onto the left half-plane, so a stable discrete filter has a stable
  equivalent, and products of filters map to products (Q1 z^-1 . Q2' has
  the equivalent of Q). ZOH has no proper inverse for the biproper blocks.
  The paper's matrices carry P_n^-1 as if it were a proper system; it is
  not (P_n has relative degree 2). We use the implemented, proper blocks:
  Q P_nd^-1 and Q1 z^-1 P_nd^-1 are biproper in discrete time and their
  Tustin equivalents are proper.
* discrete time (the 10 kHz implementation that runs): P_nd = ZOH{P_n},
  the discrete filters as implemented and the CgLp as discretised in
  components.model.cglp: the SORE by its triangle-hold (FOH) equivalent, the lead
  by its bilinear equivalent. scipy's FOH state is xi(k) = x(k) - G1 e(k);
  at the reset instants e = 0, so resetting xi is resetting x.
  Discrete counterpart of eq. resetstab: the half period must be N whole
  samples (f = 1/(2 N Ts)), and the condition is |lambda(A_rho Ad^N)| < 1.
"""
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from components.model import paper
from . import linear_model
from ..topologies import PARTIAL_RESET_SETTINGS, TOPOLOGIES, Overrides

from . import outcomes
from .common import RESIDUAL_QUANTUM, Claim, Section, kernel_independent, plt, save, verdict

TS = paper.TS
F_CONT = np.logspace(0.0, math.log10(5000.0), 400)          # Hz, continuous grid
F_CONT[[0, -1]] = 1.0, 5000.0
N_DISC = np.arange(1, 5001)                                  # half period in samples
F_DISC = 1.0 / (2.0 * N_DISC * TS)                           # 5 kHz .. 1 Hz


# ------------------------------------------------------------------ the loops
def _cglp_params(config, overrides):
    base = {**(paper.CGLP_CONFIG1 if config == "rdob1" else paper.CGLP_CONFIG2),
            "alpha": paper.CGLP_ALPHA, "gamma": 0.0}
    return {**base, **overrides}


def augmented_system(config: str, kind: str, omega_r: float, zeta_r: float, omega_f: float, alpha: float,
                     gamma: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(A, A_rho) of RDOB-1 (eq. A_2) or RDOB-2 (eq. A_3), closed by r = 0, derived from
    the topology that runs (orchestrator.report.linear_model) with these CgLp parameters.

    kind: "continuous" or "discrete". A is the base linear closed loop (CgLp
    without reset); A_rho = 1 except gamma on the two SORE states (eq. Arhocglp).
    """
    if kind not in ("continuous", "discrete"):
        raise ValueError(f"kind = {kind!r}")
    if config not in ("rdob1", "rdob2"):
        raise ValueError(f"config = {config!r}")
    cg = dict(omega_r=omega_r, zeta_r=zeta_r, omega_f=omega_f, alpha=alpha, gamma=gamma)
    return linear_model.state_space(TOPOLOGIES[config](), kind, overrides={"cglp": cg})


# --------------------------------------------------------- the reset condition
def _balanced(A, A_rho):
    """Diagonal balancing T^-1 A T: commutes with the diagonal A_rho, so the
    eigenvalues of A_rho e^{At} and A_rho Ad^N are unchanged, their rounding less."""
    if not np.allclose(A_rho, np.diag(np.diag(A_rho))):
        return A
    return scipy.linalg.matrix_balance(A, permute=False)[0]


def reset_condition(A: ArrayLike, A_rho: np.ndarray, freqs_hz: ArrayLike) -> np.ndarray:
    """max |lambda(A_rho expm(A pi/omega))| for omega = 2 pi f (continuous)."""
    A = _balanced(np.asarray(A, float), A_rho)
    t = 0.5 / np.asarray(freqs_hz, float)
    E = scipy.linalg.expm(A[None] * t[:, None, None])
    return np.abs(np.linalg.eigvals(A_rho[None] @ E)).max(axis=1)


def discrete_powers(Ad: np.ndarray, n_max: int) -> np.ndarray:
    """Ad^1 .. Ad^n_max, shape (n_max, k, k), by repeated multiplication."""
    out = np.empty((n_max,) + Ad.shape)
    P = np.eye(len(Ad))
    for i in range(n_max):
        P = Ad @ P
        out[i] = P
    return out


def reset_condition_discrete(Ad: ArrayLike, A_rho: np.ndarray, n_samples: ArrayLike) -> np.ndarray:
    """max |lambda(A_rho Ad^N)| for each half period N [samples] (discrete)."""
    n_samples = np.asarray(n_samples, int)
    Ad = _balanced(np.asarray(Ad, float), A_rho)
    powers = discrete_powers(Ad, int(n_samples.max()))[n_samples - 1]
    return np.abs(np.linalg.eigvals(A_rho[None] @ powers)).max(axis=1)


def base_margin(A: ArrayLike, kind: str) -> float:
    """max Re(lambda) (continuous) or max |lambda| (discrete) of the base loop."""
    lam = np.linalg.eigvals(A)
    return float(lam.real.max()) if kind == "continuous" else float(np.abs(lam).max())


def analyse(config: str, overrides: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Both time domains of one configuration and setting: dict of floats/bools/curves."""
    p = _cglp_params(config, overrides or {})
    out = {"settings": {k: float(v) for k, v in p.items()}}
    for kind in ("continuous", "discrete"):
        A, A_rho = augmented_system(config, kind, **p)
        base = base_margin(A, kind)
        base_ok = base < 0.0 if kind == "continuous" else base < 1.0
        if kind == "continuous":
            curve, freqs = reset_condition(A, A_rho, F_CONT), F_CONT
        else:
            curve, freqs = reset_condition_discrete(A, A_rho, N_DISC), F_DISC
        lam = np.linalg.eigvals(A)       # A_rho = I: the base loop's own contraction
        linear = (np.exp(lam.real.max() * 0.5 / freqs) if kind == "continuous"
                  else np.abs(lam).max() ** N_DISC.astype(float))
        i = int(np.argmax(curve))
        out[kind] = {"base": base, "base_stable": bool(base_ok), "max": float(curve[i]),
                     "f_max_hz": float(freqs[i]), "stable": bool(base_ok and curve[i] < 1.0),
                     "reset_excess": float(np.max(curve - linear)),
                     "curve": curve, "linear": linear, "freqs": freqs, "states": int(len(A))}
    return out


# ------------------------------------------------------------------ the section
def _entry(res):
    c, d = res["continuous"], res["discrete"]
    return kernel_independent({"max_abs_eig": c["max"], "stable": c["stable"], "f_max_hz": c["f_max_hz"],
            "discrete_max_abs_eig": d["max"], "discrete_stable": d["stable"],
            "discrete_f_max_hz": d["f_max_hz"],
            "reset_excess": c["reset_excess"], "discrete_reset_excess": d["reset_excess"],
            "base_linear_max_real_eig": c["base"], "base_linear_discrete_max_abs_eig": d["base"],
            "base_linear_stable": bool(c["base_stable"] and d["base_stable"]),
            "continuous_discrete_agree": bool(c["stable"] == d["stable"])},
                              residuals=("reset_excess", "discrete_reset_excess"))


def _figure(results, out_dir):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    styles = {("published", "continuous"): ("C0", "-"), ("published", "discrete"): ("C0", "--"),
              ("partial reset", "continuous"): ("C2", "-"), ("partial reset", "discrete"): ("C2", "--")}
    for ax, config in zip(axes, ("rdob1", "rdob2")):
        for setting in ("published", "partial reset"):
            res = results[config][setting]
            for kind in ("continuous", "discrete"):
                r = res[kind]
                color, ls = styles[setting, kind]
                label = f"{setting} ({outcomes.describe_settings(res['changed'])}), {kind}"
                ax.plot(r["freqs"], r["curve"], color=color, ls=ls, label=label)
        pub = results[config]["published"]
        ax.plot(pub["continuous"]["freqs"], pub["continuous"]["linear"], color="0.5", ls=":",
                label="published, no reset (A_rho = I), continuous")
        ax.axhline(1.0, color="k", lw=1.0, label="|lambda| = 1")
        ax.set_xscale("log")
        ax.set_ylim(0.0, 1.05)
        ax.set_xlabel("input frequency f = omega / 2 pi [Hz]")
        ax.set_title(f"{config.upper()}: eq. resetstab")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("max |lambda(A_rho e^{A pi/omega})| [-]")
    name = save(fig, out_dir, "stability_resetstab.png")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0), sharey=True)
    for ax, config in zip(axes, ("rdob1", "rdob2")):
        for setting in ("published", "partial reset"):
            for kind in ("continuous", "discrete"):
                r = results[config][setting][kind]
                color, ls = styles[setting, kind]
                ax.plot(r["freqs"], r["curve"] - r["linear"], color=color, ls=ls, label=f"{setting}, {kind}")
        ax.axhline(0.0, color="k", lw=1.0)
        ax.set_xscale("log")
        ax.set_xlabel("input frequency f = omega / 2 pi [Hz]")
        ax.set_title(f"{config.upper()}: effect of the reset")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("max|lambda(A_rho E)| - max|lambda(E)| [-]")
    return [name, save(fig, out_dir, "stability_reset_effect.png")]


def _hidden_mode(config, kind):
    """The slowest closed-loop mode of the base loop and where it comes from (for the notes)."""
    p = _cglp_params(config, {})
    A, _ = augmented_system(config, kind, **p)
    lam = np.linalg.eigvals(A)
    return lam[np.argmax(lam.real)] if kind == "continuous" else lam[np.argmax(np.abs(lam))]


def compute(fmu_dir: str | Path, settings: Mapping[str, Overrides]) -> tuple[dict, dict, dict]:
    """(results {config: {setting: analyse()}}, co-simulated outcomes, summary {config: entry})."""
    results = {}
    for c in ("rdob1", "rdob2"):
        results[c] = {"published": analyse(c), "partial reset": analyse(c, settings[c]["cglp"])}
        results[c]["published"]["changed"] = {}
        results[c]["partial reset"]["changed"] = settings[c]["cglp"]
    cosim = outcomes.outcomes(fmu_dir, settings)
    summary = {}
    for config in ("rdob1", "rdob2"):
        pub, part = results[config]["published"], results[config]["partial reset"]
        runs = cosim[config]
        entry = _entry(pub)
        entry["partial_reset"] = {**_entry(part), "settings": part["settings"]}
        entry["cosim"] = runs
        ok = {"published": runs["published"]["status"] == "ok",
              "partial_reset": runs["partial reset"]["status"] == "ok"}
        entry["cosim_ok"] = ok
        entry["agrees_with_cosim"] = {
            kind: bool(pub[kind]["stable"] == ok["published"] and part[kind]["stable"] == ok["partial_reset"])
            for kind in ("continuous", "discrete")}
        summary[config] = entry
    return results, cosim, summary


def claims(results: dict, cosim: dict, summary: dict, settings: Mapping[str, Overrides]) -> list[Claim]:
    """The base loops' stability, then eq. resetstab for each configuration as published."""
    bases = {cfg: results[cfg]["published"] for cfg in results}
    base_ok = all(r[k]["base_stable"] for r in bases.values() for k in ("continuous", "discrete"))
    out = [Claim(
        "§4.1 / eq. resetstab premise: the base linear closed loops (CgLp without reset) are stable",
        "", "; ".join(f"{cfg}: max Re(lambda) = {r['continuous']['base']:.4g} 1/s, "
                      f"max |z| = {r['discrete']['base']:.6f}" for cfg, r in bases.items()),
        verdict(base_ok), "eigenvalues of the closed loops, published CgLp designs with gamma = 1 "
        "(continuous and 10 kHz discrete).")]
    for config in ("rdob1", "rdob2"):
        c, d = results[config]["published"]["continuous"], results[config]["published"]["discrete"]
        runs = cosim[config]
        label = "config-1 (RDOB-1, eq. A_2)" if config == "rdob1" else "config-2 (RDOB-2, eq. A_3)"
        out.append(Claim(
            f"§5 'The eigenvalues satisfy the stability condition' (eq. resetstab, Fig. fig:stabplots), {label}",
            "max |lambda| < 1 (no number)",
            f"max |lambda| = {c['max']:.4g} at {c['f_max_hz']:.4g} Hz (continuous), "
            f"{d['max']:.4g} at {d['f_max_hz']:.4g} Hz (discrete, 10 kHz)",
            verdict(c["stable"]),
            f"continuous A of the implemented blocks (Tustin equivalents, P_n, eq. Arhocglp) over "
            f"1 Hz..5 kHz; discrete {'agrees' if c['stable'] == d['stable'] else 'disagrees'}; "
            f"co-simulation {'agrees' if summary[config]['agrees_with_cosim']['continuous'] else 'disagrees'} "
            f"(published: {runs['published']['status']}; {outcomes.describe_settings(settings[config]['cglp'])}: "
            f"{runs['partial reset']['status']})."))
    return out


METHOD_NOTES = [
    "Augmented systems (eqs. A_2, A_3) are built from the blocks this project implements "
    "(components.model.designs), closed by a generic SISO interconnection with the direct "
    "feedthrough solved as (I - D M)^-1; the controller loop e = r - y is closed for both "
    "configurations (the printed A_2 treats u as an external input).",
    "Continuous time: plant P_n(s), CgLp of eq. Arhocglp, and the bilinear (Tustin) equivalents "
    "of the discrete filters (exact inverse of the substitution; stable maps to stable, products "
    "to products). The paper's matrices treat P_n^-1 as proper; it is not. We use the implemented "
    "proper blocks instead: Q P_nd^-1 and Q1 z^-1 P_nd^-1 are biproper in discrete time and their "
    "Tustin equivalents are proper.",
    "Discrete time (10 kHz, what runs): P_nd = ZOH{P_n}, the filters as implemented, the SORE by "
    "its triangle-hold (FOH) equivalent and the lead by its bilinear equivalent, as in "
    "components/model/cglp.py. The half period must be N samples: f = 5000/N Hz, N = 1..5000, "
    "condition max |lambda(A_rho Ad^N)| < 1.",
    "Grid: continuous 400 log-spaced frequencies 1 Hz..5 kHz; A_rho = 1 except gamma on the two "
    "SORE states. Verdict 'stable per eq. resetstab' = base linear loop stable and max < 1.",
]
"""What the section's method is, in words: the same for any setting."""


def _where_the_maximum_sits(results: dict) -> str:
    bases = {cfg: results[cfg]["published"] for cfg in results}
    zeros = np.roots(paper.P_N_ZEROS[0])
    zero = zeros[np.argmax(zeros.imag)]
    modes = {cfg: (_hidden_mode(cfg, "continuous"), _hidden_mode(cfg, "discrete")) for cfg in results}
    return ("Where the maximum sits: " + "; ".join(
        f"{cfg} at {r['continuous']['f_max_hz']:.4g} Hz (continuous) / {r['discrete']['f_max_hz']:.4g} Hz "
        f"(discrete)" for cfg, r in bases.items())
        + ". The slowest closed-loop modes are " + "; ".join(
        f"{cfg}: {m[0].real:.4g} {'+-' if m[0].imag else ''}{abs(m[0].imag):.4g}j rad/s continuous, "
        f"|z| = {abs(m[1]):.6f} discrete" for cfg, m in modes.items())
        + f", beside the lightly damped P_n zero pair ({zero.real:.4g} +- {zero.imag:.4g}j rad/s) that the "
        "estimator's P_nd^-1 cancels and so keeps as a hidden mode; max |lambda| follows "
        "e^{Re(lambda) pi/omega}. As omega -> infinity A_rho e^{A pi/omega} -> A_rho, whose eigenvalue is 1, "
        "so the supremum over all omega is 1 for any loop and the strict inequality can only be checked "
        "on a bounded grid.")


def _residual(x: float) -> str:
    """A difference of eigenvalue magnitudes: its rounding-level part is the BLAS kernel's, not the loop's."""
    return f"below {RESIDUAL_QUANTUM:.0e}".replace("e-0", "e-") if abs(x) < RESIDUAL_QUANTUM else f"{x:.3g}"


def notes(results: dict, cosim: dict, summary: dict, runtime: float) -> list[str]:
    resetstab = {cfg: {"published": pub_stable, "published, hysteresis off": pub_stable,
                       "partial reset": results[cfg]["partial reset"]["continuous"]["stable"]}
                 for cfg in results for pub_stable in [results[cfg]["published"]["continuous"]["stable"]]}
    disagree = [f"{cfg} {case}" for cfg in cosim for case, row in cosim[cfg].items()
                if (row["status"] == "ok") != resetstab[cfg][case]]
    return METHOD_NOTES + [
        "Co-simulated outcomes of the same settings (1 s, the main job's experiment: 30 Hz reference "
        "of 1 um, default hysteresis, 0.5 nm sensor noise, seed 0), computed in this run, beside eq. "
        "resetstab's continuous verdict:\n\n" + outcomes.markdown(cosim, resetstab) + "\n\n"
        + outcomes.criteria_note(),
        _where_the_maximum_sits(results),
        "What the reset changes (second figure): RDOB-1 "
        f"{_residual(summary['rdob1']['discrete_reset_excess'])} (discrete) / "
        f"{_residual(summary['rdob1']['reset_excess'])} (continuous) at most: with the nominal plant "
        "F P_nd + F_b = Q1 z^-1 (P_nd^-1 P_nd - 1) = 0, so "
        "the CgLp of RDOB-1 sits in a loop of zero linear gain and its resets cannot move an eigenvalue "
        "in discrete time (continuous: only the small P_n / Tustin mismatch couples it). RDOB-2: the "
        f"reset raises max |lambda| by up to {_residual(summary['rdob2']['discrete_reset_excess'])} (discrete) / "
        f"{_residual(summary['rdob2']['reset_excess'])} (continuous).",
        "Test and co-simulation: eq. resetstab fixes the reset instants at t_k = k pi/omega, the zero "
        "crossings of an exogenous sinusoid, and asks whether the forced periodic response is "
        "attractive. In both RDOBs the CgLp resets on its own input (a loop signal), so its reset "
        "instants depend on the state, and the run also has the hysteresis, the sensor noise and the "
        "amplifier limit; for RDOB-1 these are all that drive the CgLp (its input is the filtered "
        "disturbance estimate). 'stable' by the test is compared with status ok in the co-simulation: "
        + (("they disagree for " + ", ".join(disagree)) if disagree else "they agree for every run")
        + ".",
        f"Section computed in {runtime:.1f} s.",
    ]


def section(out_dir: Path, fmu_dir: str | Path = "fmus",
            settings: Mapping[str, Overrides] = PARTIAL_RESET_SETTINGS) -> Section:
    """eq. resetstab for the published and the partial-reset ``settings``, beside the
    co-simulated outcome of the same settings (report.outcomes)."""
    t0 = time.perf_counter()
    results, cosim, summary = compute(fmu_dir, settings)
    said = claims(results, cosim, summary, settings)
    figs = _figure(results, out_dir)
    return Section("Stability of the RDOB configurations (eq. resetstab)", {"stability": summary},
                   said, [(figs[0], "max |lambda(A_rho e^{A pi/omega})| (continuous, solid) and "
                                    "max |lambda(A_rho Ad^N)| (discrete, dashed) against the input "
                                    "frequency, published and partial-reset CgLp settings; dotted: no "
                                    "reset (A_rho = I) (paper Fig. fig:stabplots)."),
                          (figs[1], "What the reset adds: max |lambda| with A_rho minus max |lambda| "
                                    "with A_rho = I (E = e^{A pi/omega}, discrete Ad^N).")],
                   notes(results, cosim, summary, time.perf_counter() - t0))
