"""The simulated piezo experiment of section 5.7 (Results), from co-simulations.

Open loop: the plant FMU alone, 100 V sine at 10 and 50 Hz (Figs. fig:hyst1,
fig:CPSD1). Closed loop: the 30 Hz reference (1 um) through hinf, dob and
the RDOBs (Figs. fig:CPSD2, fig:set_1_CPSD, fig:hyst4a). The RDOBs are
compared in their partial-reset settings (topologies.PARTIAL_RESET_SETTINGS);
the published designs' outcomes (status and metrics) are reported too. Noise attenuation is measured
apart, with hysteresis off and a zero reference, so that e is the sensor
noise's way through each loop.
"""
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from components.model.paper import SENSOR_GAIN, TS
from ..defaults import DEFAULTS
from ..observer.results import SPLIT_HZ
from ..experiment import run
from ..topologies import PARTIAL_RESET_SETTINGS, variant_name

from .common import KIND, NOT_COMPARABLE, Claim, Section, cosimulate, plt, save, verdict

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

LOOPS = ("hinf", "dob", "rdob1", "rdob2")
F_REF = DEFAULTS["ref_freq"]          # Hz, the closed-loop reference
NM_PER_V = 1e3 / SENSOR_GAIN


def _hysteresis_axes(ax: "Axes", xlabel: str, title: str) -> None:
    """A hysteresis loop's axes: displacement [µm] over ``xlabel``, grid and legend."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("displacement [µm]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()


def cpsd(e_nm: np.ndarray, Ts: float = TS) -> tuple[np.ndarray, np.ndarray]:
    """(f [Hz], cumulative PSD [nm^2]) of a signal in nm; its last value is the mean square."""
    spectrum = np.abs(np.fft.rfft(e_nm - np.mean(e_nm))) ** 2 / e_nm.size ** 2
    spectrum[1:] *= 2.0
    return np.fft.rfftfreq(e_nm.size, Ts), np.cumsum(spectrum)


def cpsd_comparison(curves: Sequence[tuple[str, np.ndarray, np.ndarray]], title: str,
                    split: float = SPLIT_HZ) -> "Figure":
    """Figure of cumulative error PSDs [(legend, f, cumulative)] (each run's RunResult.cpsd): left, 1 Hz
    to ``split`` on log-log axes (as the paper); right, what each curve adds above ``split`` on linear axes
    (cumulative minus its value at ``split``), where the loops differ by a few nm^2 out of thousands."""
    fig, (low, high) = plt.subplots(1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [1, 1.4]})
    for legend, f, c in curves:
        at_split = np.interp(split, f, c)
        part = (f > 0) & (f <= split)
        line, = low.loglog(f[part], c[part], label=legend)
        part = f >= split
        high.plot(f[part], c[part] - at_split, color=line.get_color(),
                  label=f"{legend}: {c[-1] - at_split:.2f} nm² above {split:g} Hz")
    low.set_xlim(1.0, split)
    low.set_ylabel("cumulative error power [nm²]")
    low.set_title(f"up to {split:g} Hz (logarithmic axes)")
    high.axvline(228, color="grey", ls=":", label="corner of Q, 228 Hz")
    high.set_xlim(split, max(f[-1] for _, f, _ in curves))
    high.set_ylabel(f"error power added above {split:g} Hz [nm²]")
    high.set_title(f"above {split:g} Hz (linear frequency axis)")
    for ax in (low, high):
        ax.set_xlabel("frequency [Hz]")
        ax.grid(True, which="both", alpha=0.3)
    low.legend()
    high.legend(fontsize="small")
    fig.suptitle(title)
    return fig


def loop_opening(x: np.ndarray, y: np.ndarray, points: int = 201) -> float:
    """Widest vertical distance between the rising and falling branches of y(x)."""
    rising = np.gradient(x) > 0
    grid = np.linspace(np.min(x), np.max(x), points)[5:-5]
    branch = []
    for part in (rising, ~rising):
        order = np.argsort(x[part])
        branch.append(np.interp(grid, x[part][order], y[part][order]))
    return float(np.max(np.abs(branch[0] - branch[1])))


def last_period(signals: Mapping[str, np.ndarray], f: float) -> dict[str, np.ndarray]:
    n = int(round(1.0 / (f * TS)))
    return {k: v[-n:] for k, v in signals.items()}


def section(out_dir: Path, fmu_dir: str | Path = "fmus", progress: Callable[[], object] | None = None) -> Section:
    figures, claims, notes = [], [], []
    tick = progress or (lambda: None)

    # --- open loop: Figs. fig:hyst1 and fig:CPSD1 ---------------------------
    fig, ax = plt.subplots(figsize=(6.5, 5))
    openings = {}
    for f in (10.0, 50.0):
        res = run("openloop", stop_time=4.0 / f, ref_amp=100.0, ref_freq=f, fmu_dir=fmu_dir, **KIND)
        p = last_period(res.signals, f)
        openings[f] = loop_opening(p["u"], p["displacement"]) / np.ptp(p["displacement"])
        ax.plot(p["u"], p["displacement"], label=f"{f:.0f} Hz (opening {100 * openings[f]:.1f} % of p-p)")
        if f == 10.0:
            ol = res
        tick()
    _hysteresis_axes(ax, "amplifier voltage u [V]", "Open-loop hysteresis, 100 V sine")
    figures.append((save(fig, out_dir, "fig_hyst1_openloop.png"),
                    "Fig. fig:hyst1: open-loop hysteresis at 10 and 50 Hz"))
    claims.append(Claim("The piezo's hysteresis is frequency dependent (Fig. fig:hyst1)", "",
                        f"loop opening {100 * openings[10.0]:.1f} % (10 Hz) vs {100 * openings[50.0]:.1f} % (50 Hz)",
                        verdict(openings[50.0] > 1.05 * openings[10.0]),
                        "here through P_n's lag only: the Bouc-Wen model itself is rate independent"))
    claims.append(Claim("... and asymmetric (Fig. fig:hyst1)", "", "symmetric with the default asymmetry = 0",
                        NOT_COMPARABLE, "a modelling choice: the PiezoPlant parameter 'asymmetry' makes it so"))
    # open-loop error: what the plant does beyond its nominal linear model
    import scipy.signal as sg
    from components.model.designs import p_nd
    linear = sg.lfilter(*_ba(p_nd()), ol.signals["u"])
    e_ol = (ol.signals["y"] - linear) * NM_PER_V
    f_ol, c_ol = cpsd(e_ol[-int(round(3 / (10.0 * TS))):])      # the last three whole periods
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.semilogx(f_ol[1:], c_ol[1:])
    for k in range(1, 10):
        ax.axvline(10 * k, color="grey", lw=0.5, ls=":")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("cumulative PSD of open-loop error [nm²]")
    ax.set_title("Open-loop error y - P_n u at 10 Hz actuation: cumulative PSD")
    ax.grid(True, which="both", alpha=0.3)
    figures.append((save(fig, out_dir, "fig_CPSD1_openloop.png"), "Fig. fig:CPSD1: CPSD of the open-loop error, 10 Hz"))
    spectrum = np.diff(np.r_[0.0, c_ol])
    harmonic = (np.abs(f_ol - 10.0 * np.round(f_ol / 10.0)) < 0.5 * (f_ol[1] - f_ol[0])) & (f_ol > 0)
    share = float(spectrum[harmonic].sum() / spectrum.sum())
    claims.append(Claim("Open-loop error: power at integer multiples of 10 Hz (Fig. fig:CPSD1)", "",
                        f"{100 * share:.1f} % of the error power at multiples of 10 Hz",
                        verdict(share > 0.9), "error = y - P_nd u (what the nominal model misses)"))
    tick()

    # --- closed loop at 30 Hz -------------------------------------------------
    results, published = {}, {}
    for name in LOOPS:
        results[name] = cosimulate(_variant(name), fmu_dir)
        tick()
        if name in PARTIAL_RESET_SETTINGS:
            published[name] = cosimulate(name, fmu_dir)
    distortion = {}
    for name, res in results.items():
        e = res.signals["e"][-int(round(27 / (F_REF * TS))):] * NM_PER_V     # 27 whole periods
        f, c = cpsd(e)
        power = np.diff(np.r_[0.0, c])
        k = np.round(f / F_REF)
        overtone = (np.abs(f - F_REF * k) < 0.5 * (f[1] - f[0])) & (k >= 2)
        distortion[name] = float(power[overtone].sum())     # hysteresis residual: harmonics of 30 Hz
    for fname, names, title, caption in (
            ("fig_CPSD2_hinf_dob.png", ("hinf", "dob"), "H-infinity control with and without the DOB",
             "Fig. fig:CPSD2: H-inf with and without DOB"),
            ("fig_set_1_CPSD.png", ("dob", "rdob1", "rdob2"), "Linear DOB against the two resetting DOBs",
             "Fig. fig:set_1_CPSD: DOB, RDOB-1, RDOB-2")):
        fig = cpsd_comparison([(results[n].status["run"], *results[n].cpsd) for n in names],
                              f"{title}: cumulative PSD of the tracking error, 30 Hz reference of 1 µm")
        figures.append((save(fig, out_dir, fname), caption))
    fig, ax = plt.subplots(figsize=(6.5, 5))
    widths = {}
    for name, res in results.items():
        p = last_period(res.signals, F_REF)
        ref_um = p["r"] / SENSOR_GAIN
        widths[name] = loop_opening(ref_um, p["displacement"])
        if name != "hinf":
            ax.plot(ref_um, p["displacement"], label=f"{res.status['run']} (opening {1e3 * widths[name]:.1f} nm)")
    _hysteresis_axes(ax, "reference [µm]", "Closed-loop hysteresis at 30 Hz")
    figures.append((save(fig, out_dir, "fig_hyst4a_closedloop.png"),
                    "Fig. fig:hyst4a: displacement against reference at 30 Hz"))

    # --- noise alone ------------------------------------------------------------
    noise_rms = {}
    for name in LOOPS:
        res = run(_variant(name), fmu_dir=fmu_dir, hysteresis=False, ref_amp=0.0, **KIND)
        moved = res.signals["displacement"][res.signals["time"] >= 0.1] * 1e3
        noise_rms[name] = float(np.sqrt(np.mean(moved ** 2)))    # true motion caused by sensor noise
        tick()

    m = {name: res.metrics for name, res in results.items()}
    low = {n: m[n]["error_energy_below_200hz_nm2"] for n in LOOPS}
    high = {n: m[n]["error_energy_above_200hz_nm2"] for n in LOOPS}
    claims += [
        Claim("Linear DOB better than H-inf alone below Q's corner (Fig. fig:CPSD2)", "",
              f"error energy < 200 Hz: dob {low['dob']:.0f} vs hinf {low['hinf']:.0f} nm^2",
              verdict(low["dob"] < low["hinf"])),
        Claim("... and worse than H-inf alone above it", "",
              f"> 200 Hz: dob {high['dob']:.1f} vs hinf {high['hinf']:.1f} nm^2", verdict(high["dob"] > high["hinf"])),
        Claim("RDOB-1 clearly better than the linear DOB above 200 Hz (Fig. fig:set_1_CPSD)", "",
              f"> 200 Hz: rdob1 {high['rdob1']:.1f} vs dob {high['dob']:.1f} nm^2",
              verdict(high["rdob1"] < high["dob"]),
              "RDOB-1 with partial reset; its reset harmonics land above 200 Hz"),
        Claim("RDOB-1 slightly worse or better than the DOB up to 200 Hz", "",
              f"< 200 Hz: rdob1 {low['rdob1']:.0f} vs dob {low['dob']:.0f} nm^2",
              verdict(abs(low["rdob1"] / low["dob"] - 1) < 0.25), "'slightly' read as within 25 %"),
        Claim("RDOB-2 greatly better than the DOB at higher frequencies", "",
              f"> 200 Hz: rdob2 {high['rdob2']:.1f} vs dob {high['dob']:.1f} nm^2",
              verdict(high["rdob2"] < high["dob"])),
        Claim("RDOB-1 compensates hysteresis better (than RDOB-2 and the DOB; Fig. fig:hyst4a)", "",
              ", ".join(f"{_label(n)} {distortion[n]:.2f} nm^2" for n in ("dob", "rdob1", "rdob2")),
              verdict(distortion["rdob1"] < min(distortion["rdob2"], distortion["dob"])),
              "error power at the overtones of 30 Hz (2nd..): what hysteresis leaves; the loop openings "
              + ", ".join(f"{_label(n)} {1e3 * widths[n]:.0f} nm" for n in ("dob", "rdob1", "rdob2"))
              + " are dominated by the loop's linear lag at 30 Hz"),
        Claim("RDOB-2 attenuates noise better (section 5.7, conclusions)", "",
              ", ".join(f"{_label(n)} {noise_rms[n]:.3f} nm" for n in LOOPS),
              verdict(noise_rms["rdob2"] < min(noise_rms["rdob1"], noise_rms["dob"])),
              "RMS displacement caused by the 0.5 nm sensor noise (hysteresis off, zero reference)"),
        Claim("Both RDOBs perform better than the linear DOB (conclusions)", "",
              ", ".join(f"{_label(n)} {m[n]['rms_error_nm']:.1f} nm RMS" for n in ("dob", "rdob1", "rdob2")),
              verdict(max(m["rdob1"]["rms_error_nm"], m["rdob2"]["rms_error_nm"]) < m["dob"]["rms_error_nm"])),
    ]
    for name, res in published.items():
        st, pm = res.status, res.metrics
        claims.append(Claim(f"{_label(name)} as published runs on the piezo (section 5.7)", "",
                            f"{_outcome(res)}; RMS e {pm['rms_error_nm']:.1f} nm, "
                            f"> 200 Hz {pm['error_energy_above_200hz_nm2']:.0f} nm^2",
                            verdict(st["status"] == "ok"),
                            "co-simulation, 10 kHz, default plant; 'runs' read as status ok (bounded, "
                            "amplifier clipping < 1 % of the samples)"))
    notes.append("Closed-loop runs: 1 s, 30 Hz reference of 0.2 V = 1 um, sensor noise 1e-4 V (0.5 nm), default "
                 "Bouc-Wen hysteresis, seed 0, Gauss-Seidel master; metrics after 0.1 s. RDOBs compared in "
                 "their partial-reset settings: " + "; ".join(_variant(n) for n in PARTIAL_RESET_SETTINGS)
                 + ". As published: " + "; ".join(f"{n} {_outcome(r)}" for n, r in published.items()) + ".")
    piezo = {name: {"rms_error": m[name]["rms_error_nm"], "error_energy_below_200hz": low[name],
                    "error_energy_above_200hz": high[name], "hysteresis_loop_width_um": widths[name],
                    "overtone_error_energy": distortion[name],
                    "noise_displacement_rms": noise_rms[name],
                    "settings": PARTIAL_RESET_SETTINGS.get(name, {}),
                    "published_status": published[name].status["status"] if name in published else "ok"}
             for name in LOOPS}
    piezo["units"] = {"rms_error": "nm", "error_energy_below_200hz": "nm^2", "error_energy_above_200hz": "nm^2",
                      "hysteresis_loop_width_um": "um", "noise_displacement_rms": "nm",
                      "overtone_error_energy": "nm^2"}
    piezo["openloop_opening_fraction"] = {"10hz": openings[10.0], "50hz": openings[50.0]}
    return Section("6. Simulated piezo experiment (section 5.7)", {"piezo": piezo}, claims, figures, notes)


def _variant(name):
    """The run compared for a loop: the partial-reset variant of an RDOB, else the loop itself."""
    settings = PARTIAL_RESET_SETTINGS.get(name)
    return variant_name(name, settings) if settings else name


def _outcome(res):
    """'saturated (clip 100.0 %, max |u_p| 4.85e+06 V)' or 'diverged at 14.0 ms (cglp.y)'."""
    st, m = res.status, res.metrics
    if st["status"] == "diverged":
        return f"diverged at {1e3 * st['time']:.1f} ms ({st['signal']} = {st['value']:.3g} V)"
    return (f"{st['status']} (clip {100 * m['clip_fraction']:.1f} %, max |u_p| {m['max_abs_u_p_v']:.3g} V, "
            f"largest {m['largest_internal']['signal']} {m['largest_internal']['value_v']:.3g} V)")


def _label(name):
    return {"hinf": "H-inf", "dob": "DOB", "rdob1": "RDOB-1", "rdob2": "RDOB-2"}[name]


def _ba(num_den):
    from components.model.lti import z_inverse
    return z_inverse(*num_den)
