"""Human-readable summary of an FMU's interface (``rdob info``)."""
from __future__ import annotations

import zipfile
from typing import TYPE_CHECKING

from fmpy import read_model_description

from components.packaging.fmu_check import FMUFileError, check_fmu_file

if TYPE_CHECKING:
    from pathlib import Path

    from fmpy.model_description import ModelDescription

__all__ = ["FMUFileError", "read_description", "describe"]


def read_description(path: str | Path) -> ModelDescription:
    """fmpy's model description of ``path``, after components.packaging.fmu_check found the file sound
    (so that nothing damaged reaches fmpy's extraction or loader); else FMUFileError."""
    problem = check_fmu_file(path)
    if problem is not None:
        raise FMUFileError(f"{path}: {problem}")
    try:
        return read_model_description(str(path), validate=True)
    except Exception as exc:  # fmpy raises plain Exceptions for a description its schema rejects
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FMUFileError(f"{path}: invalid FMU ({first})") from None


def platforms(path: str | Path) -> list[str]:
    """The binaries/<platform>/ folders an FMU carries (linux64, win64, ...), sorted."""
    with zipfile.ZipFile(path) as archive:
        return sorted({n.split("/")[1] for n in archive.namelist()
                       if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[2]})


def describe(path: str | Path) -> str:
    """Text table of inputs, outputs and parameters with start values and units."""
    md = read_description(path)
    kinds = " and ".join(k for k, e in (("co-simulation", md.coSimulation), ("model exchange", md.modelExchange)) if e)
    lines = [f"{md.modelName}  (FMI {md.fmiVersion} {kinds}, GUID {md.guid})",
             f"  platforms: {', '.join(platforms(path)) or 'none (no binaries/<platform>/ folder)'}"]
    if md.description:
        lines.append(f"  {md.description}")
    for causality in ("input", "output", "parameter"):
        rows = [v for v in md.modelVariables if v.causality == causality]
        if not rows:
            continue
        lines.append(f"{causality}s:")
        width = max(len(v.name) for v in rows)
        for v in rows:
            start = "" if v.start is None else f"= {v.start}"
            unit = f"[{v.unit}]" if getattr(v, "unit", None) else ""
            lines.append(f"  {v.name:<{width}} {v.type:<7} {start:<26} {unit:<8} {v.description or ''}")
    return "\n".join(lines)
