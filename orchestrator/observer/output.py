"""A run's files written as one unit, under a lock on the output folder.

``folder(out)`` locks <out> (``fcntl.flock`` on the folder itself, so no
lock file is left; <out>/.lock where a file system refuses that) for as long
as a run or a whole ``rdob run`` job writes there. A second run on the same
folder fails at once, in one line: waiting would only replace one result by
the other unseen, possibly hours later. The lock's first holder also finishes
or removes what a killed run left (see below).

``Staged`` is one run's pair: the data file (<run>.csv or .parquet,
streamed during the run) and <run>.json, with the run's other files
(``extra``: <run>.cpsd.csv, named with its sha256 in the JSON), are written into a hidden staging
folder <out>/.rdob-staging-*, which is on the same file system, and are
then moved into place. The JSON carries the ``run_id`` (uuid4) and the data
file's name, format and sha256 (a Parquet file carries the run id in its
metadata too; the CSV keeps ``time,r,y,...`` as its first line for
existing readers). The commit: both files fsynced, a ``COMMITTED`` marker
written into the staging folder, data, extras then JSON renamed over the old set,
the staging folder removed. A run killed before the marker leaves only a
staging folder, removed by the next run on <out>; one killed after the
marker (during the two renames, microseconds) is finished by the next run.

A write error (disk full) raises OSError naming the final file, and the
previous pair stays as it was.
"""
from __future__ import annotations

import errno
import fcntl
import hashlib
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from components.packaging.files import strict_json, write_atomically

STAGING = ".rdob-staging-"
MARKER = "COMMITTED"
_held = {}                 # realpath -> [fd, depth]: the locks this process holds


class OutputBusy(Exception):
    """Another run holds the output folder."""


@contextmanager
def folder(out: str | Path) -> Iterator[Path]:
    """Hold the lock on ``out`` (created if missing); re-entrant within a process."""
    out = Path(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    key = os.path.realpath(out)
    if key in _held:
        _held[key][1] += 1
        try:
            yield out
        finally:
            _held[key][1] -= 1
        return
    fd = _lock(out)
    _held[key] = [fd, 1]
    try:
        recover(out)
        yield out
    finally:
        del _held[key]
        os.close(fd)
        if created:                                   # a run refused before writing leaves no folder
            try:
                out.rmdir()
            except OSError:
                pass


def _lock(out):
    fd = os.open(out, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except BlockingIOError:
            raise OutputBusy(f"--out {out}: in use by another rdob run (it holds the folder's lock); "
                             f"wait for it to end or choose another --out") from None
        except OSError as exc:
            if exc.errno not in (errno.EBADF, errno.EINVAL, errno.ENOLCK, errno.EOPNOTSUPP):
                raise
    except BaseException:
        os.close(fd)
        raise
    os.close(fd)                                   # no flock on folders here: a lock file
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise OutputBusy(f"--out {out}: in use by another rdob run (it holds {out / '.lock'}); "
                         f"wait for it to end or choose another --out") from None
    return fd


def recover(out: str | Path) -> None:
    """Finish the commits a killed run had begun, remove the staging folders of the others."""
    for stage in Path(out).glob(STAGING + "*"):
        marker = stage / MARKER
        if marker.exists():
            for name in marker.read_text().split():
                if (stage / name).exists():
                    os.replace(stage / name, Path(out) / name)
        shutil.rmtree(stage, ignore_errors=True)


def sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class Staged:
    """One run's pair, staged in <out>/.rdob-staging-* until ``commit``; ``discard`` removes what is left."""

    def __init__(self, out: str | Path, label: str, fmt: str) -> None:
        self.out, self.label, self.fmt = Path(out), label, fmt
        self.run_id = str(uuid.uuid4())
        self.data_name, self.json_name = f"{label}.{fmt}", f"{label}.json"
        self.dir = Path(self.guard(self.out / self.data_name, tempfile.mkdtemp, prefix=STAGING, dir=out))
        self.data = self.dir / self.data_name
        self.extras = []

    def extra(self, name: str, data: bytes) -> dict[str, str]:
        """Stage another file of the run (bytes), committed with the pair before the JSON;
        returns its entry for the JSON ({file, sha256})."""
        self.guard(self.out / name, write_atomically, self.dir / name, data)
        self.extras.append(name)
        return {"file": name, "sha256": hashlib.sha256(data).hexdigest()}

    def guard(self, final: Path, function: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Run a write; an OSError names the final file (and says nothing was replaced)."""
        try:
            return function(*args, **kwargs)
        except OSError as exc:
            if exc.errno is None:
                raise
            raise OSError(exc.errno, f"{exc.strerror}; nothing replaced", str(final)) from None

    def data_entry(self, rows: int, columns: list[str], every: int) -> dict[str, Any]:
        """The JSON's description of the data file (after it is closed)."""
        return {"file": self.data_name, "format": self.fmt, "sha256": sha256(self.data),
                "rows": rows, "columns": columns, "record_every": every}

    def commit(self, record: Mapping[str, Any]) -> None:
        """Write the JSON, then move the set into place (data first, the extras, then JSON)."""
        final_json = self.out / self.json_name
        text = (strict_json(record, indent=2, sort_keys=True) + "\n").encode()
        self.guard(final_json, write_atomically, self.dir / self.json_name, text)
        names = (self.data_name, *self.extras, self.json_name)
        for name in names:
            self.guard(self.out / name, _fsync, self.dir / name)
        self.guard(final_json, write_atomically, self.dir / MARKER, "".join(f"{n}\n" for n in names).encode())
        _fsync(self.dir)
        for name in names:
            os.replace(self.dir / name, self.out / name)
        _fsync(self.out)
        self.discard()

    def discard(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _fsync(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
