"""The describing functions of SORE and CgLp (paper section 3,
Figs. fig:GFORE and fig:CgLp), with the higher harmonics beside them."""
from pathlib import Path

import numpy as np

from components.model import describing, paper
from components.model.cglp import CgLp, sore_matrices

from .common import Claim, Section, bode_axes, kernel_independent, plt, save, verdict

W = np.logspace(-2, 4, 600)          # omega / omega_r


def _deg(H):
    return np.degrees(np.unwrap(np.angle(H)))


def clegg_phase() -> float:
    """Phase [deg] of the Clegg integrator's describing function (section 3): A = 0, B = C = 1, full reset."""
    return float(np.degrees(np.angle(
        describing.describing_function([1.0], [[0.0]], [1.0], [1.0], 0.0, [[0.0]])[0, 0])))


def sore_against_low_pass() -> tuple[np.ndarray, np.ndarray]:
    """(SORE first, third and fifth harmonics, linear second-order low-pass) over W, zeta_r = 1 (any omega_r)."""
    A, B, C, D = sore_matrices(1.0, 1.0)
    sore = describing.describing_function(W, A, B, C, D, np.zeros((2, 2)), harmonics=(1, 3, 5))
    return sore, 1.0 / ((1j * W) ** 2 + 2j * W + 1)


def sore_figure(sore: np.ndarray, linear: np.ndarray, advantage: np.ndarray, out_dir: Path) -> str:
    fig, mag, ph = bode_axes("SORE (describing function) vs linear 2nd-order low-pass, zeta_r = 1")
    for H, label in ((sore[0], "SORE, first harmonic (eq. eq:tf)"), (linear, "linear low-pass")):
        mag.plot(W, 20 * np.log10(np.abs(H)), label=label)
        ph.plot(W, _deg(H), label=label)
    ph.plot(W, advantage, "--", label="phase advantage")
    for ax in (mag, ph):
        ax.set_xlabel("normalised frequency omega / omega_r [-]")
        ax.legend()
    return save(fig, out_dir, "fig_GFORE_sore.png")


def cglp_figure(H: np.ndarray, out_dir: Path) -> str:
    """Fig. fig:CgLp: first harmonic (magnitude, phase) and the 3rd and 5th relative to it."""
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8), sharex=True)
    axes[0].plot(W, 20 * np.log10(np.abs(H[0])))
    axes[0].set_ylabel("|H1| [dB]")
    axes[0].set_title("CgLp, omega_f = 100 omega_r, zeta_r = 1: first harmonic and HOSIDF")
    axes[1].plot(W, _deg(H[0]))
    axes[1].set_ylabel("phase H1 [deg]")
    for n, h in ((3, H[1]), (5, H[2])):
        axes[2].plot(W, 20 * np.log10(np.abs(h) / np.abs(H[0])), label=f"|H{n}| / |H1|")
    axes[2].set_ylabel("harmonic / first [dB]")
    axes[2].set_xlabel("normalised frequency omega / omega_r [-]")
    axes[2].legend()
    for ax in axes:
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    return save(fig, out_dir, "fig_CgLp.png")


def max_leads(ratios: np.ndarray) -> np.ndarray:
    """The CgLp's maximum lead [deg] (zeta_r = 1) for each omega_f / omega_r."""
    return np.array([_deg(CgLp(omega_r=1.0, omega_f=r, zeta_r=1.0, Ts=1e-9).describing_function(
        np.logspace(-1, np.log10(r), 400))[0]).max() for r in ratios])


def max_lead_figure(ratios: np.ndarray, leads: np.ndarray, out_dir: Path) -> str:
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogx(ratios, leads, "o-")
    ax.axhline(128.1, ls="--", c="k", label="paper: up to 128.1 deg")
    ax.set_xlabel("omega_f / omega_r [-]")
    ax.set_ylabel("maximum phase lead [deg]")
    ax.set_title("CgLp maximum lead (zeta_r = 1)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save(fig, out_dir, "fig_CgLp_max_lead.png")


def config1_claims(H1: complex, H3: complex, H5: complex) -> list[Claim]:
    """The config-1 CgLp at omega_q = 228 Hz: its lead, Q's remaining lag, its reset harmonics."""
    lead228 = float(np.degrees(np.angle(H1)))
    return [Claim("Config-1 CgLp lead at omega_q = 228 Hz (section 5.4)", "almost 79 deg",
                  f"{lead228:.2f} deg (gain {20 * np.log10(abs(H1)):.1f} dB)", verdict(abs(lead228 - 79) < 1.0)),
            Claim("... leaving 11 deg of lag with Q at 228 Hz", "11 deg", f"{90 - lead228:.1f} deg",
                  verdict(abs(90 - lead228 - 11) < 1.0), "Q's phase is -90 deg at 228 Hz by design"),
            Claim("Reset harmonics 'may hurt' (Recommendations): their size for config-1 at 228 Hz", "",
                  f"|H3|/|H1| = {abs(H3) / abs(H1):.2f}, |H5|/|H1| = {abs(H5) / abs(H1):.2f}",
                  "not comparable", "the paper gives no number; these are large (HOSIDF of eq. eq:tf)")]


def section(out_dir: Path) -> Section:
    figures, claims = [], []
    clegg = clegg_phase()
    claims.append(Claim("Clegg integrator phase (section 3)", "-38.1 deg", f"{clegg:.2f} deg",
                        verdict(abs(clegg + 38.1) < 0.1), "eq. eq:tf with A_r = 0, A_rho = 0"))
    sore, linear = sore_against_low_pass()
    advantage = _deg(sore[0]) - _deg(linear)
    limit = float(advantage[-1])
    figures.append((sore_figure(sore, linear, advantage, out_dir),
                    "Fig. fig:GFORE: SORE describing function against the linear second-order low-pass"))
    claims.append(Claim("SORE phase advantage over the linear low-pass at high frequency (Fig. fig:GFORE)",
                        "128.2 deg", f"{limit:.2f} deg at 10^4 omega_r", verdict(abs(limit - 128.2) < 0.1),
                        "the limit is 128.15 deg; the paper rounds it to 128.2"))
    H = CgLp(omega_r=1.0, omega_f=100.0, zeta_r=1.0, Ts=1e-9).describing_function(W, harmonics=(1, 3, 5))
    figures.append((cglp_figure(H, out_dir), "Fig. fig:CgLp: CgLp describing function (omega_f = 100 omega_r) "
                                             "and its 3rd and 5th harmonics"))
    claims.append(gain_claim(H[0]))
    ratios = np.logspace(1, 5, 17)
    leads = max_leads(ratios)
    figures.append((max_lead_figure(ratios, leads, out_dir), "Maximum CgLp lead as omega_f/omega_r grows"))
    max_lead = float(leads[-1])
    claims.append(Claim("CgLp maximum lead for omega_f >> omega_r (section 3.4)", "up to 128.1 deg",
                        f"{max_lead:.1f} deg at omega_f = 10^5 omega_r", verdict(127.0 < max_lead < 128.2),
                        "rises monotonically towards the SORE limit 128.15 deg"))
    H1, H3, H5 = CgLp().describing_function([2 * np.pi * 228.0], harmonics=(1, 3, 5))[:, 0]
    claims += config1_claims(H1, H3, H5)
    summary = kernel_independent({"describing_function": {
        "clegg_phase_deg": clegg, "sore_phase_advantage_deg": limit,
        "cglp_config1_phase_228hz_deg": float(np.degrees(np.angle(H1))), "cglp_max_lead_deg": max_lead,
        "cglp_config1_h3_over_h1_228hz": float(abs(H3) / abs(H1)),
        "cglp_config1_h5_over_h1_228hz": float(abs(H5) / abs(H1))}})
    notes = ["Describing functions from eq. eq:tf with its matrix fraction read as the left division "
             "(I + A_rho e^{A pi/w})^-1 (I - A_rho) (see the project README); HOSIDF for odd n from the same "
             "steady state. Both are checked against an exact piecewise simulation in tests/test_reset.py."]
    return Section("1-2. Describing functions (SORE, CgLp)", summary, claims, figures, notes)


GAIN_TOLERANCE_DB = 3.0
"""Section 3.4's "a gain of one (0 dB)" over the lead band [omega_r, omega_f], read as the first
harmonic's gain within this many dB of 0 dB (0.71 to 1.41) everywhere in the band."""
CONFIG1_BANDS_HZ = ((paper.CGLP_CONFIG1["omega_r"] / (2 * np.pi), paper.CGLP_CONFIG1["omega_f"] / (2 * np.pi)),
                    (30.0, 500.0))
"""Where the config-1 CgLp's gain is reported: its lead band omega_r..omega_f, and 30-500 Hz (the
reference's harmonics up to Q's corner and the |S_c| peak)."""


def gain_range(H1: np.ndarray) -> tuple[float, float]:
    """(min, max) of |H1|."""
    return float(np.abs(H1).min()), float(np.abs(H1).max())


def config1_gains() -> list[tuple[float, float, float, float]]:
    """[(f_lo, f_hi [Hz], min |H1|, max |H1|)] of the config-1 CgLp over CONFIG1_BANDS_HZ (400 log-spaced points)."""
    out = []
    for lo, hi in CONFIG1_BANDS_HZ:
        f = np.logspace(np.log10(lo), np.log10(hi), 400)
        out.append((lo, hi, *gain_range(CgLp().describing_function(2 * np.pi * f)[0])))
    return out


def gain_claim(H1: np.ndarray) -> Claim:
    """Section 3.4 / Fig. fig:CgLp: 'a gain of one (0 dB)' with lead over [omega_r, omega_f]: the first
    harmonic over W (omega_f = 100 omega_r, zeta_r = 1) and the config-1 CgLp, within GAIN_TOLERANCE_DB."""
    lo, hi = gain_range(H1[(W >= 1.0) & (W <= 100.0)])
    config1 = config1_gains()
    ranges = [(lo, hi)] + [(a, b) for _, _, a, b in config1]
    ok = all(abs(20 * np.log10(x)) <= GAIN_TOLERANCE_DB for r in ranges for x in r)
    text = "; ".join([f"|H1| {lo:.2f} to {hi:.2f} ({_db(lo)} to {_db(hi)} dB) over omega_r..omega_f "
                      "(omega_f = 100 omega_r)"] + [f"config-1 {a:.2f} to {b:.2f} ({_db(a)} to {_db(b)} dB) "
                                                   f"from {f0:g} to {f1:g} Hz" for f0, f1, a, b in config1])
    return Claim("CgLp: constant gain of one (0 dB) with lead over omega_r..omega_f (section 3.4, Fig. fig:CgLp)",
                 "0 dB", f"{text}; max lead {float(_deg(H1).max()):.1f} deg", verdict(ok),
                 f"criterion: |H1| within {GAIN_TOLERANCE_DB:g} dB of 0 dB "
                 f"({10 ** (-GAIN_TOLERANCE_DB / 20):.2f} to {10 ** (GAIN_TOLERANCE_DB / 20):.2f}) across the band")


def _db(x: float) -> str:
    return f"{20 * np.log10(x):.1f}"
