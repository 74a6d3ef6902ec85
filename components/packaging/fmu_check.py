"""Is a file a sound FMU, and is it one rdob-cosim built? Plain standard library.

The one place for the checks that ``rdob info``, every FMU load and the builders'
up-to-date test share:

* ``check_fmu_file(path)`` says in a few words what is wrong with a file (empty,
  truncated, not a ZIP archive, a member failing its CRC, a malformed model
  description, a modelIdentifier naming no binary, a GUID that does not follow
  from the digest it claims), or None for a sound FMU;
* ``identity(path)`` reads who made it: an FMU of ours names, in its model
  description's generationTool, the rdob-cosim builder and the sha256 digest of
  the sources it was built from, and its GUID is ``guid_for(builder, digest)``.
  Nothing else marks an FMU as ours;
* ``verdict(path, model, builder, digest)`` is what ``ensure_built`` and
  ``ensure_native`` do with the file where the FMU of ``model`` belongs.

Each file is inspected once per process and content (the result is kept by its
stat signature): a CRC check reads every member, ~8 ms for a pythonfmu FMU.
"""
from __future__ import annotations

import functools
import os
import posixpath
import re
import sys
import uuid
import xml.etree.ElementTree as ET
import zipfile
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .files import remove_stale_staging

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

PYTHONFMU_BUILDER = "components/packaging/pythonfmu_build.py"
NATIVE_BUILDER = "components/packaging/native_build.py"
NAMESPACES = {PYTHONFMU_BUILDER: uuid.UUID("8a4c3a52-5d0e-4d4b-9f53-1f2d7c3e6b10"),
              NATIVE_BUILDER: uuid.UUID("3f0c2b1e-93a4-4c36-9a8e-6d1f0b8e2a71"),
              # the same builders under the paths they had before components/packaging/: FMUs in users'
              # folders that name them are ours, so rdob may replace them when stale
              "components/packaging.py": uuid.UUID("8a4c3a52-5d0e-4d4b-9f53-1f2d7c3e6b10"),
              "components/native_build.py": uuid.UUID("3f0c2b1e-93a4-4c36-9a8e-6d1f0b8e2a71")}
"""The GUID namespace of each builder: the same sources give the two kinds different GUIDs."""

LIBRARY_SUFFIXES = {"linux64": ".so", "linux32": ".so", "win64": ".dll", "win32": ".dll",
                    "darwin64": ".dylib"}
"""FMI 2.0's binaries/<platform>/ folders, each with the extension of its libraries."""
FMI3_LIBRARY_SUFFIXES = {f"{arch}-{system}": suffix
                         for arch in ("aarch32", "aarch64", "riscv32", "riscv64", "x86", "x86_64", "ppc32", "ppc64")
                         for system, suffix in (("linux", ".so"), ("windows", ".dll"), ("darwin", ".dylib"))}
"""FMI 3.0's binaries/<arch>-<sys>/ folders (its platform tuples), each with the extension of its libraries."""
_TOOL = re.compile(r"^rdob-cosim (\S+) .*sources sha256:([0-9a-f]{64})$")
_EARLIER = re.compile(r"^resources/rdob_[a-z0-9]+_[0-9a-f]+\.py$")
"""The slave module of a pythonfmu FMU rdob-cosim built before generationTool named the digest
(a native one said 'rdob-cosim ...' without it)."""


class FMUFileError(ValueError):
    """The file is not a usable FMU (or not one rdob may replace); the message says why, in one line."""


@functools.cache         # every run's up-to-date check asks it of each FMU (uuid5: ~0.1 ms)
def guid_for(builder: str, digest: str) -> str:
    """The GUID (without braces) of the FMU ``builder`` makes from sources with sha256 ``digest``."""
    return str(uuid.uuid5(NAMESPACES[builder], digest))


def generation_tool(builder: str, detail: str, digest: str) -> str:
    """The generationTool text of our FMUs, e.g. 'rdob-cosim components/packaging/pythonfmu_build.py (PythonFMU 0.7.0),
    sources sha256:<digest>': it carries the digest the GUID follows from."""
    return f"rdob-cosim {builder} ({detail}), sources sha256:{digest}"


@dataclass(frozen=True)
class Identity:
    """What an FMU's model description says about its origin."""
    model_name: str
    model_identifier: str
    guid: str
    generation_tool: str
    earlier: bool = False      # built by an rdob-cosim whose generationTool named no digest

    @property
    def builder(self) -> str | None:
        found = _TOOL.match(self.generation_tool)
        return found.group(1) if found and found.group(1) in NAMESPACES else None

    @property
    def digest(self) -> str | None:
        """The digest of the sources it was built from, when our generationTool names one."""
        return _TOOL.match(self.generation_tool).group(2) if self.builder else None

    @property
    def ours(self) -> bool:
        """Built by rdob-cosim: our builder and digest named, and the GUID follows from them."""
        return self.builder is not None and self.guid == "{%s}" % guid_for(self.builder, self.digest)


@dataclass(frozen=True)
class Inspection:
    problem: str | None = None        # what is wrong, None for a sound FMU
    identity: Identity | None = None  # None when the model description could not be read


_SEEN = {}


def inspect(path: str | os.PathLike[str]) -> Inspection:
    """The Inspection of the file at ``path`` (kept per stat signature: a rewritten file is read again)."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return Inspection("no such file")
    except OSError as exc:
        return Inspection(f"cannot be read ({exc.strerror or exc})")
    key = (os.path.realpath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _SEEN:
        try:
            _SEEN[key] = _inspect(path, st.st_size)
        except OSError as exc:
            return Inspection(f"cannot be read ({exc.strerror or exc})")
    return _SEEN[key]


def check_fmu_file(path: str | os.PathLike[str]) -> str | None:
    """What is wrong with the FMU file at ``path``, in a few words; None when it is sound."""
    return inspect(path).problem


def identity(path: str | os.PathLike[str]) -> Identity | None:
    """The Identity of the FMU at ``path``; None when its model description cannot be read."""
    return inspect(path).identity


def _inspect(path, size):
    if size == 0:
        return Inspection("empty file (0 bytes)")
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as f:
            zip_start = f.read(4) == b"PK\x03\x04"
        return Inspection(f"truncated: a ZIP archive without its end ({size} bytes)" if zip_start
                          else "not an FMU (not a ZIP archive)")
    try:
        with zipfile.ZipFile(path) as archive:
            return _inspect_archive(archive)
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError) as exc:   # a damaged directory
        return Inspection(f"damaged ZIP archive ({_first_line(exc)})")


def _inspect_archive(archive):
    names = archive.namelist()
    unsafe = next((n for n in names if _leaves_folder(n)), None)
    if unsafe is not None:               # refused before anything is extracted
        return Inspection(f"unsafe path in archive ({unsafe!r} leaves the FMU folder)")
    if "modelDescription.xml" not in names:
        return Inspection("not an FMU (no modelDescription.xml)")
    if _damaged(archive, "modelDescription.xml"):
        return Inspection("damaged: modelDescription.xml fails its CRC check")
    try:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    except ET.ParseError as exc:
        return Inspection(f"invalid FMU (malformed modelDescription.xml: {exc})")
    cosim = root.find("CoSimulation")
    if root.tag != "fmiModelDescription" or cosim is None or not cosim.get("modelIdentifier"):
        return Inspection("invalid FMU (malformed modelDescription.xml: no fmiModelDescription with a "
                          "CoSimulation modelIdentifier)")
    tool = root.get("generationTool") or ""
    earlier = not _TOOL.match(tool) and (tool.startswith("rdob-cosim ") or (
        tool.startswith("PythonFMU ") and any(map(_EARLIER.match, names))))
    found = Identity(root.get("modelName") or "", cosim.get("modelIdentifier"),
                     root.get("guid") or root.get("instantiationToken") or "",   # FMI 2.0, FMI 3.0
                     tool, earlier)
    damaged = next((n for n in names if n != "modelDescription.xml" and _damaged(archive, n)), None)
    if damaged is not None:
        return Inspection(f"damaged: {damaged} fails its CRC check", found)
    suffixes = FMI3_LIBRARY_SUFFIXES if (root.get("fmiVersion") or "").startswith("3.") else LIBRARY_SUFFIXES
    for interface in ("CoSimulation", "ModelExchange"):       # an importer loads the one it uses
        element = root.find(interface)
        missing = None if element is None else _missing_binary(names, element.get("modelIdentifier") or "", suffixes)
        if missing is not None:
            return Inspection(f"{interface} {missing}", found)
    if found.builder is not None and not found.ours:
        return Inspection(f"GUID {found.guid} does not follow from the source digest its "
                          "generationTool names", found)
    return Inspection(None, found)


def _leaves_folder(name):
    clean = posixpath.normpath(name.replace("\\", "/"))
    return clean.startswith(("/", "../")) or clean == ".." or ":" in clean.split("/")[0]


def _damaged(archive, name):
    """True when the member does not decompress to the bytes its CRC describes."""
    try:
        with archive.open(name) as member:
            while member.read(1 << 20):
                pass
        return False
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, NotImplementedError):
        return True


def _missing_binary(names, model_identifier, suffixes):
    """A binaries/<platform>/ folder without the library the modelIdentifier names (what an
    importer loads), in words; None when every platform's folder has it. ``suffixes``: the
    platform folders of the FMU's FMI version and their libraries' extensions."""
    folders = {}
    for name in names:
        parts = name.split("/")
        if len(parts) == 3 and parts[0] == "binaries" and parts[1] in suffixes and parts[2]:
            folders.setdefault(parts[1], []).append(parts[2])
    here = ("linux64", "x86_64-linux")           # the folders an importer on this kind of machine loads: named first
    for platform, files in sorted(folders.items(), key=lambda item: (item[0] not in here, item[0])):
        library = model_identifier + suffixes[platform]
        if library not in files:
            return (f"modelIdentifier '{model_identifier}' names no binary: binaries/{platform}/ has "
                    f"{', '.join(sorted(files))}, not {library}")
    return None


def _first_line(exc):
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


# --- what the builders do with the file where an FMU of theirs belongs ----------------
KEEP, BUILD, REBUILD, REFUSE = "keep", "build", "rebuild", "refuse"


_KEPT = set()
"""(path, stat signature, model, builder, digest) of the files ``verdict`` kept: every run asks again."""


def verdict(path: str | os.PathLike[str], model: str, builder: str, digest: str) -> tuple[str, str | None]:
    """(action, reason) for the file at ``path`` where ``builder`` puts the FMU of ``model``,
    built from sources with sha256 ``digest`` (``_verdict``), the same file (stat signature)
    kept without a second look."""
    try:
        st = os.stat(path)
        key = (os.fspath(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, model, builder, digest)
    except OSError:
        key = None
    if key in _KEPT:
        return KEEP, None
    action, reason = _verdict(path, model, builder, digest)
    if action == KEEP and key is not None:
        _KEPT.add(key)
    return action, reason


def _verdict(path, model, builder, digest):
    """(action, reason) for the file at ``path`` where ``builder`` puts the FMU of ``model``,
    built from sources with sha256 ``digest``:

    * BUILD when there is no file;
    * KEEP when it is ours, of ``model``, sound and built from these sources by ``builder``;
    * REBUILD when it is ours and of ``model`` (identity: builder, digest and GUID agree) but
      stale or damaged in a way its readable model description shows, or an earlier build of
      ours (``Identity.earlier``);
    * REFUSE otherwise: a file whose origin cannot be read (empty, truncated, not a ZIP
      archive, a damaged or malformed model description) or that is not ours is never replaced.
    """
    if not os.path.lexists(path):
        return BUILD, "missing"
    found = inspect(path)
    who = found.identity
    if who is None:
        return REFUSE, f"{found.problem}; cannot tell who built it"
    if who.earlier and who.model_name == model:
        return REBUILD, "built by an rdob-cosim that did not record its source digest"
    if not who.ours:
        reason = found.problem or f"generationTool '{who.generation_tool}' is not rdob-cosim's builder"
        return REFUSE, f"{reason}; not an FMU rdob-cosim built"
    if who.model_name != model:
        return REFUSE, f"holds model '{who.model_name}', not {model}"
    if found.problem is not None:
        return REBUILD, found.problem
    if who.builder != builder:
        return REBUILD, f"built by {who.builder}, not {builder}"
    if who.digest != digest:
        return REBUILD, "stale (built from other sources)"
    return KEEP, None


def plan_builds(paths: Mapping[str, str | os.PathLike[str]], builder: str,
                digest_of: Callable[[str], str]) -> dict[str, tuple[str, str]]:
    """{model: reason} of the FMUs to (re)build among ``paths`` ({model: path}), ``digest_of(model)``
    the current source digest; FMUFileError naming every file it refuses to replace (one line)."""
    todo, refused = {}, []
    for folder in {os.path.dirname(os.fspath(p)) or "." for p in paths.values()}:
        remove_stale_staging(folder)             # what a build killed before its renames left
    for model, path in paths.items():
        action, reason = verdict(path, model, builder, digest_of(model))
        if action == REFUSE:
            refused.append(f"{path}: {reason}")
        elif action != KEEP:
            todo[model] = (action, reason)
    if refused:
        raise FMUFileError("; ".join(refused) + "; left as it is: delete it to have rdob-cosim's FMU built there")
    return todo


def announce_rebuilds(out_dir: str | os.PathLike[str], todo: Mapping[str, tuple[str, str]]) -> None:
    """One stderr line per FMU about to be replaced, with the reason (a missing one is built
    without a word)."""
    for model, (action, reason) in todo.items():
        if action == REBUILD:
            print(f"rdob: rebuilding {os.path.join(out_dir, model + '.fmu')}: {reason}", file=sys.stderr)
