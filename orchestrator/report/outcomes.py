"""The co-simulated outcome of each RDOB setting, as the report states it.

Runs RDOB-1 and RDOB-2 as published, as published without hysteresis, and
in the given partial-reset settings (the main job's experiment, orchestrator.defaults), and
tabulates each run's status (orchestrator.observer.outcome) with the metrics behind
it. Nothing here is typed in: change a setting and the table changes.
"""
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..observer.outcome import CRITERIA
from ..topologies import Overrides

CONFIGS = ("rdob1", "rdob2")


def outcomes(fmu_dir: str | Path, settings: Mapping[str, Overrides]) -> dict[str, dict[str, dict[str, Any]]]:
    """{config: {case: row}}; cases 'published', 'published, hysteresis off', 'partial reset'."""
    table = {}
    for config in CONFIGS:
        cases = {"published": ({}, True), "published, hysteresis off": ({}, False),
                 "partial reset": (settings[config], True)}
        from .common import cosimulate
        table[config] = {}
        for case, (overrides, hysteresis) in cases.items():
            res = cosimulate(config, fmu_dir, overrides=overrides or None, hysteresis=hysteresis)
            s, m = res.status, res.metrics
            table[config][case] = {
                "settings": overrides.get("cglp", {}), "status": s["status"],
                "diverged_at_s": s.get("time"), "diverged_signal": s.get("signal"),
                "clip_fraction": m["clip_fraction"], "max_abs_u_p_v": m["max_abs_u_p_v"],
                "largest_internal": m["largest_internal"], "rms_error_nm": m["rms_error_nm"],
                "error_energy_above_200hz_nm2": m["error_energy_above_200hz_nm2"],
                "reset_count": m.get("reset_count")}
    return table


def describe_settings(cglp: Mapping[str, float]) -> str:
    """'gamma 0.9, omega_f 2pi 1250 rad/s' (or 'as published')."""
    if not cglp:
        return "as published"
    return ", ".join(f"{k} 2pi {v / (2 * math.pi):.6g} rad/s" if k.startswith("omega") else f"{k} {v:g}"
                     for k, v in cglp.items())


def markdown(table: Mapping[str, Mapping[str, Mapping[str, Any]]],
             resetstab: Mapping[str, Mapping[str, bool]] | None = None) -> str:
    """The outcome table in Markdown; ``resetstab`` {config: {case: bool}} adds eq. resetstab's verdict."""
    head = ["run", "CgLp", "hysteresis", "status", "clip [%]", "max \\|u_p\\| [V]", "largest signal [V]",
            "RMS e [nm]", "E > 200 Hz [nm²]", "resets"]
    if resetstab:
        head.append("eq. resetstab")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for config, cases in table.items():
        for case, row in cases.items():
            big = row["largest_internal"]
            status = row["status"] + (f" at {1e3 * row['diverged_at_s']:.1f} ms ({row['diverged_signal']})"
                                      if row["status"] == "diverged" else "")
            cells = [config, describe_settings(row["settings"]), "off" if "off" in case else "on", status,
                     f"{100 * row['clip_fraction']:.1f}", f"{row['max_abs_u_p_v']:.4g}",
                     f"{big['signal']} {big['value_v']:.4g}", f"{row['rms_error_nm']:.1f}",
                     f"{row['error_energy_above_200hz_nm2']:.1f}",
                     "-" if row["reset_count"] is None else str(row["reset_count"])]
            if resetstab:
                verdict = resetstab.get(config, {}).get(case)
                cells.append("-" if verdict is None else ("stable" if verdict else "not stable"))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def criteria_note() -> str:
    return "Statuses: " + "; ".join(f"**{k}**: {v}" for k, v in CRITERIA.items()) + "."
