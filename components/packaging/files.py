"""File helpers shared by the FMU builders and the orchestrator: reproducible
archives, atomic writes and strict JSON. Plain standard library (no FMI, no pythonfmu)."""
from __future__ import annotations

import io
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Mapping

ZIP_DATE = (2020, 1, 1, 0, 0, 0)
"""Timestamp of every archive entry, so that rebuilding gives identical bytes."""


def archive_bytes(entries: Mapping[str, bytes]) -> bytes:
    """A reproducible zip of {name: bytes}: sorted entries, fixed timestamps and modes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in sorted(entries):
            info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, entries[name])
    return buffer.getvalue()


def strict_json(value: object, indent: int | None = None, sort_keys: bool = False) -> str:
    """JSON text of ``value`` that every strict parser reads (RFC 8259 has no NaN or Infinity):
    a non-finite float becomes null (the record says why elsewhere), a numpy scalar or array
    its Python value, anything else without a JSON form its str()."""
    return json.dumps(_json_ready(value), indent=indent, sort_keys=sort_keys, allow_nan=False)


def _json_ready(value):
    if value is None or isinstance(value, (str, int)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if hasattr(value, "tolist"):          # numpy scalars and arrays
        return _json_ready(value.tolist())
    return str(value)


def umask() -> int:
    """The process's file-creation mask. Read from /proc where there is one:
    os.umask can only read it by setting it, which would race with threads
    creating files meanwhile."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


STAGING = ".rdob-staging-"
"""Start of the name of a file being written (write_atomically): .rdob-staging-<name>.<pid>.<random>."""


def remove_stale_staging(folder: str | os.PathLike[str]) -> None:
    """Remove the staging files in ``folder`` whose writer is gone (killed before its rename: SIGKILL,
    power loss), told by the process id in their name; a live writer's file is left alone."""
    try:
        staged = [p for p in Path(folder).glob(STAGING + "*.*.*") if p.is_file()]
    except OSError:
        return
    for path in staged:
        pid = path.name.rsplit(".", 2)[1]
        if pid.isdigit() and not _alive(int(pid)):
            try:
                path.unlink()
            except OSError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:                    # EPERM: another user's live process
        return True
    return True


def cache_dir() -> Path:
    """Where rdob keeps what it can make again (the compiled executor, the generated model descriptions):
    $RDOB_CACHE_DIR, else $XDG_CACHE_HOME/rdob-cosim (default ~/.cache/rdob-cosim)."""
    if os.environ.get("RDOB_CACHE_DIR"):
        return Path(os.environ["RDOB_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rdob-cosim"


def write_atomically(path: str | os.PathLike[str], data: bytes, mode: int = 0o666) -> None:
    """Write ``data`` to ``path`` through a staging file in the same folder (removing those that
    killed writers left there), then rename it into place. The file gets ``mode`` less the umask,
    as open() gives (mkstemp's 0600 would make results and FMUs unreadable to the group)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(path.parent)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f"{STAGING}{path.name}.{os.getpid()}.")
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), mode & ~umask())
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
