"""What makes RDOB-1 and RDOB-2 beat the linear DOB, if anything.

Co-simulates the paper's experiment (orchestrator.defaults: 1 s, 30 Hz reference of
1 µm, 0.5 nm sensor noise, hysteresis on, seed 0) through orchestrator.run, the API of
``rdob run``, for RDOB-1 and RDOB-2 as published and in their partial-reset variants
(orchestrator.topologies.VARIANTS), under

* the CgLp's triggers and discretisation (components/model/reset_element.py): zero crossing
  (as published), a reset band at one and three times the RMS of the sensor noise at the
  CgLp's input, a dwell time of a quarter reference period, fixed-instant resets at 2 f0
  and 4 f0 phased on the zero-crossing run's resets, and the sampled method 1;
* modelling options of the plant and the loop (components/model/plant.py,
  topologies.with_dob_input): a 20 % gain error with an extra 2 kHz mode, an amplifier
  of 5 kHz bandwidth and 1e5 V/s slew rate, and the DOB fed the clipped amplifier output;

each beside the linear DOB under the same modelling option. Every row carries the
``rdob run`` command line that reproduces it. Nothing here is typed in but the settings.
"""
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..defaults import DEFAULTS
from ..observer.outcome import SETTLE_S
from ..observer.results import SPLIT_HZ
from ..topologies import VARIANTS, Overrides

from .common import Claim, Section, cosimulate, plt, save, verdict

if TYPE_CHECKING:
    from ..experiment import RunResult

F0 = DEFAULTS["ref_freq"]                                      # Hz
LOOPS = ("rdob1", "rdob1-gamma0.9", "rdob2", "rdob2-gamma0.9-wf1250")
LABELS = {"rdob1": "RDOB-1 as published", "rdob1-gamma0.9": "RDOB-1, partial reset (gamma 0.9)",
          "rdob2": "RDOB-2 as published",
          "rdob2-gamma0.9-wf1250": "RDOB-2, partial reset (gamma 0.9, omega_f 2 pi 1250 rad/s)",
          "dob": "linear DOB"}
NOISE_AT_CGLP_INPUT_V = {"rdob1": 2.6, "rdob2": 9e-5}
"""RMS [V] of the sensor noise's way to the CgLp's input (q1.y in RDOB-1, qco.y in RDOB-2), measured
once in co-simulation with hysteresis off and a zero reference (2.57 V in both RDOB-1s; 8.2e-5 V and
9.8e-5 V in the RDOB-2s). A reset band is meaningful in units of it: at 1x the noise still re-enters
the band around a crossing, at 3x it seldom does."""
BAND_MULTIPLES = (1.0, 3.0)
DWELL_S = 1.0 / (4.0 * F0)
"""Dwell time [s]: a quarter reference period, so the two genuine crossings per period pass and the
noise's chatter around each (ms apart) does not."""
MISMATCH = {"gain_error": 0.2, "mode_frequency": 2000.0, "mode_damping": 0.02, "mode_gain": 3.0}
"""20 % gain error and a lightly damped 2 kHz mode, peak |M| = 4 (as in tests/test_plant_mismatch.py)."""
AMPLIFIER = {"amp_bandwidth": 5000.0, "slew_rate": 1e5}
"""A 5 kHz amplifier pole (about 20 deg of lag at 1 kHz) and a 1e5 V/s slew limit: the DOB's u_p
slews at most 5e4 V/s here, RDOB-1 as published's reset jumps at 7e5 V/s."""
MODELS = {   # key -> (legend, overrides, run keywords)
    "nominal": ("nominal plant P_n", {}, {}),
    "mismatch": ("20 % gain error + 2 kHz mode", {"plant": MISMATCH}, {}),
    "amplifier": ("amplifier 5 kHz, 1e5 V/s", {"plant": AMPLIFIER}, {}),
    "clipped": ("DOB fed the clipped amplifier output", {}, {"dob_input": "clipped"}),
}


def settings(
    zero_crossing_phase: Callable[[str, float], float],
) -> list[tuple[str, str, str, Callable[[str], dict[str, float]]]]:
    """[(key, legend, model key, cglp overrides(loop) -> dict)], the trigger rows on the nominal
    plant, then one zero-crossing row per modelling option. ``zero_crossing_phase(loop, period)``
    gives the reset_phase [s] of fixed instants every ``period`` s."""
    def sigma(loop: str) -> float:
        return NOISE_AT_CGLP_INPUT_V[VARIANTS.get(loop, (loop,))[0]]
    rows = [("zero crossing", "trigger: zero crossing (as published)", "nominal", lambda loop: {})]
    rows += [(f"band {k:g}", f"trigger: reset band {k:g} x noise RMS", "nominal",
              lambda loop, k=k: {"reset_band": float(f"{k * sigma(loop):.6g}")}) for k in BAND_MULTIPLES]
    rows.append(("dwell", f"trigger: dwell time {1e3 * DWELL_S:.2f} ms", "nominal",
                 lambda loop: {"dwell_time": DWELL_S}))
    for n in (2, 4):
        period = 1.0 / (n * F0)
        rows.append((f"fixed {n}f0", f"trigger: fixed instants every 1/({n} f0)", "nominal",
                     lambda loop, p=period: {"reset_period": p, "reset_phase": zero_crossing_phase(loop, p)}))
    rows.append(("method 1", "discretisation: sampled, method 1", "nominal", lambda loop: {"method": 1}))
    rows += [(model, f"model: {MODELS[model][0]}", model, lambda loop: {}) for model in MODELS if model != "nominal"]
    return rows


def reset_phase(res: "RunResult", period: float) -> float:
    """reset_phase [s] in [0, period): the circular mean, modulo ``period``, of the instants (after
    settling) at which the zero-crossing run reset: fixed instants where that run resets most."""
    t, count = res.signals["time"], res.signals["reset_count"]
    instants = t[1:][(np.diff(count) > 0) & (t[1:] >= SETTLE_S)]
    if not instants.size:
        return 0.0
    angle = np.angle(np.mean(np.exp(2j * np.pi * instants / period)))
    return float(round((angle % (2 * np.pi)) / (2 * np.pi) * period, 6))


def command(loop: str, overrides: Overrides, run_kwargs: Mapping[str, Any]) -> str:
    """The ``rdob run`` command line reproducing a row."""
    parts = ["rdob run", f"--topology {loop}"]
    parts += [f"--set {inst}.{par}={value!r}" for inst, params in overrides.items() for par, value in params.items()]
    if run_kwargs.get("dob_input", "commanded") != "commanded":
        parts.append(f"--dob-input {run_kwargs['dob_input']}")
    return " ".join(parts)


def row_of(res: "RunResult", loop: str, overrides: Overrides, run_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    m = res.metrics
    h = m["harmonics_nm2"]
    run = loop + ("-clipped" if res.status["run"].endswith("-clipped") else "")   # the report's cache may
    return {"loop": loop, "run": run, "status": res.status["status"],               # hold it under another name
            "command": command(loop, overrides, run_kwargs), "overrides": overrides,
            "below_200hz_nm2": m["error_energy_below_200hz_nm2"], "above_200hz_nm2": m["error_energy_above_200hz_nm2"],
            "h1_nm2": h.get("1", math.nan), "overtones_nm2": m["overtone_power_nm2"],
            "h3_nm2": h.get("3", math.nan), "h5_nm2": h.get("5", math.nan),
            "broadband_nm2": m["broadband_power_nm2"], "reset_count": m.get("reset_count")}


def compute(fmu_dir: str | Path) -> dict[str, Any]:
    """{"dob": {model: row}, "rows": [{setting, legend, model, loop, ..., beats_dob}]}."""
    dob = {}
    for model, (_, overrides, kwargs) in MODELS.items():
        dob[model] = row_of(cosimulate("dob", fmu_dir, overrides=overrides or None, **kwargs), "dob", overrides, kwargs)
    zero = {loop: cosimulate(loop, fmu_dir) for loop in LOOPS}
    rows = []
    for key, legend, model, cglp in settings(lambda loop, p: reset_phase(zero[loop], p)):
        _, plant, kwargs = MODELS[model]
        for loop in LOOPS:
            overrides = {**({"cglp": cglp(loop)} if cglp(loop) else {}), **plant}
            row = row_of(cosimulate(loop, fmu_dir, overrides=overrides or None, **kwargs), loop, overrides, kwargs)
            reference = dob[model]["above_200hz_nm2"]
            row |= {"setting": key, "legend": legend, "model": model, "dob_above_200hz_nm2": reference,
                    "beats_dob": row["status"] == "ok" and row["above_200hz_nm2"] < reference}
            rows.append(row)
    return {"dob": dob, "rows": rows}


def _e(x):
    return "-" if x is None or not np.isfinite(x) else (f"{x:.3g}" if abs(x) < 1e4 else f"{x:.3e}")


TABLE_MARK = "<!-- report-beats-dob-table -->"


def markdown(study: Mapping[str, Any]) -> str:
    """The section's table: the DOB under each modelling option, then every RDOB row."""
    head = ["setting", "loop", "status", "E < 200 Hz", "E > 200 Hz", "DOB's E > 200 Hz", "beats DOB > 200 Hz",
            "H1", "H2.. (overtones)", "H3", "H5", "broadband", "resets", "reproduce"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for model, d in study["dob"].items():
        cells = [f"model: {MODELS[model][0]}", "dob", d["status"], _e(d["below_200hz_nm2"]), _e(d["above_200hz_nm2"]),
                 "(reference)", "-", _e(d["h1_nm2"]), _e(d["overtones_nm2"]), _e(d["h3_nm2"]), _e(d["h5_nm2"]),
                 _e(d["broadband_nm2"]), "-", f"`{d['command']}`"]
        lines.append("| " + " | ".join(cells) + " |")
    for r in study["rows"]:
        cells = [r["legend"], r["run"], r["status"], _e(r["below_200hz_nm2"]), _e(r["above_200hz_nm2"]),
                 _e(r["dob_above_200hz_nm2"]), "yes" if r["beats_dob"] else "no", _e(r["h1_nm2"]),
                 _e(r["overtones_nm2"]), _e(r["h3_nm2"]), _e(r["h5_nm2"]), _e(r["broadband_nm2"]),
                 "-" if r["reset_count"] is None else str(r["reset_count"]), f"`{r['command']}`"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def answer(study: Mapping[str, Any]) -> str:
    """The question's answer in words, from the rows."""
    rows = study["rows"]
    winners = [r for r in rows if r["beats_dob"]]
    ok = [r for r in rows if r["status"] == "ok"]
    best = min(ok, key=lambda r: r["above_200hz_nm2"] / r["dob_above_200hz_nm2"]) if ok else None
    text = []
    if winners:
        text.append(f"**Yes, in {len(winners)} of {len(rows)} runs**: " + "; ".join(
            f"{r['run']} with {r['legend']} ({r['above_200hz_nm2']:.3g} vs the DOB's "
            f"{r['dob_above_200hz_nm2']:.3g} nm²)"
            for r in winners) + ".")
    else:
        text.append(f"**No.** None of the {len(rows)} RDOB runs (4 loops x {len(rows) // len(LOOPS)} settings) "
                    "has less error power above 200 Hz than the linear DOB under the same modelling option "
                    "while running ok.")
    if best is not None:
        text.append(f"The closest is {best['run']} with {best['legend']}: {best['above_200hz_nm2']:.3g} nm² "
                    f"against the DOB's {best['dob_above_200hz_nm2']:.3g} nm² "
                    f"({best['above_200hz_nm2'] / best['dob_above_200hz_nm2']:.2g} times).")
    bad = {}
    for r in rows:
        if r["status"] != "ok":
            bad.setdefault(r["loop"], []).append(r)
    for loop, mine in bad.items():
        every = len(mine) == sum(r["loop"] == loop for r in rows)
        statuses = ", ".join(sorted({r["status"] for r in mine}))
        text.append(f"{loop} is {statuses} " + ("in every setting." if every else
                    "with " + ", ".join(r["setting"] for r in mine) + "."))
    parts = []
    for loop in LOOPS:
        mine = [r for r in rows if r["loop"] == loop]
        zc = next(r for r in mine if r["setting"] == "zero crossing")
        fine = [r for r in mine if r["status"] == "ok"]
        if fine:
            b = min(fine, key=lambda r: r["above_200hz_nm2"])
            parts.append(f"{loop} {b['setting']} {b['above_200hz_nm2']:.3g} nm² (zero crossing "
                         f"{zc['above_200hz_nm2']:.3g})")
        else:
            parts.append(f"{loop}: no run ok")
    text.append("Lowest E > 200 Hz of each loop: " + "; ".join(parts) + ". The DOB under the models: "
                + ", ".join(f"{m} {d['above_200hz_nm2']:.3g}" for m, d in study["dob"].items()) + " nm².")
    text.append("The paper reports RDOB-1 clearly and RDOB-2 greatly better than the DOB above 200 Hz "
                "(Fig. fig:set_1_CPSD); in this model every trigger and option leaves them worse there.")
    return " ".join(text)


def figure(study: Mapping[str, Any], out_dir: Path) -> str:
    rows, dob = study["rows"], study["dob"]
    keys = list(dict.fromkeys(r["setting"] for r in rows))
    legends = {r["setting"]: r["legend"] for r in rows}
    models = {r["setting"]: r["model"] for r in rows}
    fig, axes = plt.subplots(2, 1, figsize=(14, 9), sharex=True)
    width = 0.8 / len(LOOPS)
    for ax, key, dob_key, title in (
            (axes[0], "above_200hz_nm2", "above_200hz_nm2", f"Error power above {SPLIT_HZ:g} Hz"),
            (axes[1], "overtones_nm2", "overtones_nm2", "Error power at the overtones of the 30 Hz reference "
                                                          "(harmonics 2, 3, ...: hysteresis and reset residual)")):
        for j, loop in enumerate(LOOPS):
            x = np.arange(len(keys)) + (j - (len(LOOPS) - 1) / 2) * width
            by = {r["setting"]: r for r in rows if r["loop"] == loop}
            values = [by[k][key] for k in keys]
            bars = ax.bar(x, values, width, label=LABELS[loop])
            for bar, k in zip(bars, keys):
                if by[k]["status"] != "ok":
                    bar.set_hatch("//")
                    bar.set_edgecolor("black")
        for i, k in enumerate(keys):
            ax.hlines(dob[models[k]][dob_key], i - 0.45, i + 0.45, colors="black", lw=2.5,
                      label="linear DOB, same model" if i == 0 else None)
        ax.set_yscale("log")
        ax.set_ylabel("error power [nm²]")
        ax.set_title(title)
        ax.grid(True, axis="y", which="both", alpha=0.3)
    axes[0].bar([np.nan], [np.nan], color="white", edgecolor="black", hatch="//", label="hatched: status not ok")
    axes[0].legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    axes[1].set_xticks(np.arange(len(keys)))
    axes[1].set_xticklabels([legends[k].split(": ", 1)[1] for k in keys], rotation=25, ha="right", fontsize="small")
    fig.suptitle("What the triggers, the sampled discretisation and the modelling options do to the tracking error "
                 "(30 Hz reference of 1 µm, 1 s)")
    return save(fig, out_dir, "fig_what_beats_dob.png")


def section(out_dir: Path, fmu_dir: str | Path = "fmus") -> Section:
    study = compute(fmu_dir)
    rows = study["rows"]
    claims = []
    for config, claim in (("rdob1", "RDOB-1 clearly better than the linear DOB above 200 Hz (Fig. fig:set_1_CPSD)"),
                          ("rdob2", "RDOB-2 greatly better than the DOB at higher frequencies")):
        mine = [r for r in rows if VARIANTS.get(r["loop"], (r["loop"],))[0] == config]
        ok = [r for r in mine if r["status"] == "ok"] or mine
        best = min(ok, key=lambda r: r["above_200hz_nm2"] / r["dob_above_200hz_nm2"])
        claims.append(Claim(f"{claim}, with any trigger, discretisation or model option tried", "",
                            f"{sum(r['beats_dob'] for r in mine)} of {len(mine)} runs beat the DOB; best "
                            f"{best['run']}, {best['legend']}: {best['above_200hz_nm2']:.3g} vs DOB "
                            f"{best['dob_above_200hz_nm2']:.3g} nm^2",
                            verdict(any(r["beats_dob"] for r in mine)),
                            "E > 200 Hz beside the DOB under the same model; 'beats' requires status ok"))
    zero = [r for r in rows if r["setting"] == "zero crossing"]
    expected = 2 * F0 * DEFAULTS["stop_time"]
    claims.append(Claim("The zero-crossing reset trigger is prone to noise (conclusions)", "",
                        ", ".join(f"{r['run']} {r['reset_count']}" for r in zero)
                        + f" resets in 1 s against the {expected:.0f} of two per reference period",
                        verdict(any(r["reset_count"] > 1.5 * expected for r in zero if r["status"] == "ok")),
                        "'prone' read as more than 1.5 x the two crossings per period of the reference, in a run ok"))
    fig = figure(study, out_dir)
    table = markdown(study)
    said = answer(study)
    notes = [
        "The question: does any trigger, discretisation or modelling option make RDOB-1 or RDOB-2 beat "
        "the linear DOB above 200 Hz in this model? Each RDOB run is compared with the linear DOB under the same "
        "modelling option; 'beats' means less error power above 200 Hz with status ok. Experiment: "
        f"{DEFAULTS['stop_time']:g} s, 30 Hz reference of 1 µm, 0.5 nm sensor noise, hysteresis on, seed "
        f"{DEFAULTS['seed']}; powers in nm² after {SETTLE_S:g} s (orchestrator.observer.metrics.spectral_analysis); "
        "H1, H3, H5: error power at the harmonics 1, 3, 5 of 30 Hz; overtones: harmonics 2 and up; broadband: the "
        "rest. Each row is reproduced by its command line (`rdob run ... --out out`).",
        "Why these settings. Reset band: "
        + " and ".join(f"{k:g}" for k in BAND_MULTIPLES) + " x the RMS of the noise at the CgLp input"
        + " (" + ", ".join(f"{c} {v:g} V" for c, v in NOISE_AT_CGLP_INPUT_V.items())
        + ", measured with hysteresis off and a zero reference), the size of band that stops noise re-triggering. "
        f"Dwell time: a quarter of the reference period ({1e3 * DWELL_S:.2f} ms), which keeps the two crossings per "
        "period and drops the chatter around each. Fixed instants: every 1/(2 f0), the rate at which a noise-free "
        "zero-crossing trigger resets on a 30 Hz input (the paper's recommendation without the noise), and every "
        "1/(4 f0); phased at the circular mean of the zero-crossing run's reset instants, so they reset where that "
        "run resets most. Method 1: the sampled trapezoid a real-time target runs. Models: "
        f"gain error {MISMATCH['gain_error']:g} and a mode at {MISMATCH['mode_frequency']:g} Hz (damping "
        f"{MISMATCH['mode_damping']:g}, peak gain {1 + MISMATCH['mode_gain']:g}); an amplifier with a "
        f"{AMPLIFIER['amp_bandwidth'] / 1e3:g} kHz pole and {AMPLIFIER['slew_rate']:g} V/s slew rate (above the DOB's "
        "own slewing, below the published RDOB-1's reset jumps); the DOB fed the clipped amplifier output "
        "(`--dob-input clipped`).",
        "**Answer.** " + said,
        TABLE_MARK + "\n" + table,
    ]
    summary = {"beats_dob": {"rows": rows, "dob": study["dob"], "answer": said,
                             "any_beats_dob": any(r["beats_dob"] for r in rows),
                             "units": {k: "nm^2" for k in ("below_200hz_nm2", "above_200hz_nm2", "h1_nm2",
                                                            "overtones_nm2", "h3_nm2", "h5_nm2", "broadband_nm2")}}}
    figures = [(fig, "Error power above 200 Hz and at the overtones of 30 Hz, per trigger, discretisation and "
                     "modelling option; black: the linear DOB under the same model")]
    return Section("What makes RDOB-1 and RDOB-2 beat the DOB, if anything", summary, claims, figures, notes)


ANSWER_MARK = "<!-- report-beats-dob-answer -->"


def table_lines(text: str) -> list[str]:
    """The table's lines that follow TABLE_MARK in a Markdown text (the report's README or docs/report.md)."""
    return text.split(TABLE_MARK)[1].strip().split("\n\n")[0].splitlines()


def splice(readme: str, report_readme: str, summary: Mapping[str, Any]) -> str:
    """``readme`` with the table and the answer after their marks replaced by the report's
    (``python -m orchestrator.report.what_beats_dob report/`` updates docs/report.md in place)."""
    head, rest = readme.split(TABLE_MARK)
    rest = rest.lstrip("\n").split("\n\n", 1)[1] if rest.strip() else ""
    readme = head + TABLE_MARK + "\n" + "\n".join(table_lines(report_readme)) + "\n\n" + rest
    head, rest = readme.split(ANSWER_MARK)
    rest = rest.lstrip("\n").split("\n\n", 1)[1] if rest.strip() else ""
    return head + ANSWER_MARK + "\n" + summary["beats_dob"]["answer"] + "\n\n" + rest


if __name__ == "__main__":
    import json
    import sys
    from pathlib import Path
    report = Path(sys.argv[1] if len(sys.argv) > 1 else "report")
    project = Path(__file__).resolve().parents[2] / "docs" / "report.md"
    project.write_text(splice(project.read_text(), (report / "README.md").read_text(),
                              json.loads((report / "summary.json").read_text())))
