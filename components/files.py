"""File helpers shared by the FMU builders and the orchestrator: reproducible
archives and atomic writes. Plain standard library (no FMI, no pythonfmu)."""
import io
import os
import tempfile
import zipfile
from pathlib import Path

ZIP_DATE = (2020, 1, 1, 0, 0, 0)
"""Timestamp of every archive entry, so that rebuilding gives identical bytes."""


def archive_bytes(entries):
    """A reproducible zip of {name: bytes}: sorted entries, fixed timestamps and modes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, entries[name])
    return buffer.getvalue()


def write_atomically(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
