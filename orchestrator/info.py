"""Human-readable summary of an FMU's interface (``rdob info``)."""
import os
import posixpath
import zipfile

from fmpy import read_model_description


class FMUFileError(Exception):
    """The file is not a readable FMU; the message says why, in one line."""


def read_description(path):
    """fmpy's model description of ``path``, or FMUFileError."""
    try:
        if not os.path.exists(path):       # is_zipfile() says False, not FileNotFoundError
            raise FMUFileError(f"{path}: no such file")
        if not zipfile.is_zipfile(path):
            raise FMUFileError(f"{path}: not an FMU (not a ZIP archive)")
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "modelDescription.xml" not in names:
                raise FMUFileError(f"{path}: not an FMU (no modelDescription.xml)")
            for name in names:                  # refuse before anything is extracted
                clean = posixpath.normpath(name.replace("\\", "/"))
                if clean.startswith(("/", "../")) or clean == ".." or ":" in clean.split("/")[0]:
                    raise FMUFileError(f"{path}: unsafe path in archive ({name!r} leaves the FMU folder)")
        return read_model_description(str(path), validate=True)
    except FMUFileError:
        raise
    except FileNotFoundError:
        raise FMUFileError(f"{path}: no such file") from None
    except Exception as exc:  # fmpy raises plain Exceptions for invalid XML
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise FMUFileError(f"{path}: invalid FMU ({first})") from None


def platforms(path):
    """The binaries/<platform>/ folders an FMU carries (linux64, win64, ...), sorted."""
    with zipfile.ZipFile(path) as archive:
        return sorted({n.split("/")[1] for n in archive.namelist()
                       if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[2]})


def describe(path):
    """Text table of inputs, outputs and parameters with start values and units."""
    md = read_description(path)
    lines = [f"{md.modelName}  (FMI {md.fmiVersion} co-simulation, GUID {md.guid})",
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
