"""Human-readable summary of an FMU's interface (``rdob info``), and of the FMUs in a folder."""
from __future__ import annotations

import zipfile
from typing import TYPE_CHECKING

from fmpy import read_model_description
from fmpy.model_description import ValidationError

from components.packaging.fmu_check import NATIVE_BUILDER, PYTHONFMU_BUILDER, FMUFileError, check_fmu_file, identity

if TYPE_CHECKING:
    from pathlib import Path

    from fmpy.model_description import ModelDescription

__all__ = ["FMUFileError", "read_description", "describe", "listing"]


def read_description(path: str | Path) -> ModelDescription:
    """fmpy's model description of ``path``, after components.packaging.fmu_check found the file sound
    (so that nothing damaged reaches fmpy's extraction or loader); else FMUFileError."""
    problem = check_fmu_file(path)
    if problem is not None:
        raise FMUFileError(f"{path}: {problem}")
    try:
        return read_model_description(str(path), validate=True)
    except ValidationError as exc:     # the schema's findings: "ERROR (line 12, column 0): Element 'X': ..."
        problems = [" ".join(str(p).split()) for p in exc.problems] or ["rejected by the FMI schema"]
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise FMUFileError(f"{path}: invalid modelDescription.xml: {problems[0]}{more}") from None
    except Exception as exc:  # fmpy raises plain Exceptions for a description it cannot read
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


KINDS = {NATIVE_BUILDER: "native", PYTHONFMU_BUILDER: "pythonfmu"}
"""The FMU kind of each of rdob-cosim's builders."""


def listing(folder: str | Path) -> list[str]:
    """One line per FMU file under ``folder``: path, kind (native, pythonfmu, or other for an FMU not
    built here), FMI version, interfaces and platforms, or what is wrong with it; [] when there is none."""
    from pathlib import Path
    rows = []
    for path in sorted(Path(folder).rglob("*.fmu")):
        try:
            md = read_description(path)
        except FMUFileError as exc:
            rows.append((str(path), "damaged", str(exc).removeprefix(f"{path}: "), "", ""))
            continue
        who = identity(path)
        kind = KINDS.get(who.builder, "other") if who is not None and who.ours else "other"
        interfaces = ", ".join(k for k, e in (("co-simulation", md.coSimulation), ("model exchange", md.modelExchange))
                               if e)
        rows.append((str(path), kind, f"FMI {md.fmiVersion}", interfaces, ", ".join(platforms(path)) or "no binaries"))
    widths = [max((len(r[i]) for r in rows), default=0) for i in range(5)]
    return ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
