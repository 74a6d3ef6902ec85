"""One FMU instance, addressed by variable name (a thin layer over fmpy).

Loads and validates the archive, instantiates it with a logger that keeps
the FMU's messages, sets parameters by name and turns FMI failures into
``FMUError`` carrying the FMU's own last message.

Load once, run many: a process validates, extracts (into a folder of
orchestrator.cosim.scratch) and parses each FMU file once, keyed by the sha256
of its bytes (``content_hash``, itself kept per stat signature), and
instantiates from that as often as it runs. ``Instance.acquire`` and
``Instance.release`` keep finished instances for the next run with the same
FMU and instance name: released, an instance is reset (fmi2Reset: the state
fmi2Instantiate left, every variable at its start value), and acquired, it
gets the new parameters; so a second run skips loading the library and
binding its functions (~3.5 ms an instance) and gives the bits of a fresh
instance (tests/test_reuse.py). Idle instances are freed and the extraction
folders removed at exit.
"""
from __future__ import annotations

import atexit
import hashlib
import itertools
import os
import re
import shutil
import sys
import tempfile
import weakref
from collections import deque
from collections.abc import Callable, Mapping
from ctypes import byref, c_void_p
from typing import TYPE_CHECKING, Any

from fmpy import extract
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
from fmpy.logging import addLoggerProxy

from . import scratch
from .info import read_description

if TYPE_CHECKING:
    from pathlib import Path

    from fmpy.model_description import ModelDescription, ModelVariable

STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")


def _clean(message):
    """pythonfmu's 'Fatal py exception encountered: [setReal] ... InputError("text")' -> text."""
    found = re.search(r"\w+\((['\"])(.*)\1\)\s*$", message, re.S)
    return (found.group(2) if found and "py exception" in message else message).replace("\n", " ").strip()


def _dispatch(env, instance, status, category, message):
    """The one logger callback of all instances: fmpy's native formatting proxy
    keeps a single Python callback for the process, so messages are routed by
    the componentEnvironment each instance registered."""
    target = _LIVE.get(env or 0)
    if target is not None and target() is not None:
        target()._log(status, category, message)


_LIVE = {}
_KEYS = itertools.count(1)
_LOGGER = fmi2CallbackLoggerTYPE(_dispatch)


class FMUError(Exception):
    """An FMI call failed; the message names the instance and the FMU's reason."""


_HASHES = {}      # stat signature -> sha256 of the file's bytes
_UNITS = {}       # sha256 -> _Unit
_IDLE = {}        # (instance class, sha256, instance name, logging) -> [released Instance]
_EXIT = []        # _unload_all, once registered with atexit


def content_hash(path: str | Path) -> str:
    """sha256 of the file's bytes, read once per stat signature (a rewritten file is read again)."""
    st = os.stat(path)
    key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)   # the file (device, inode), as it is now
    if key not in _HASHES:
        with open(path, "rb") as f:
            _HASHES[key] = hashlib.file_digest(f, "sha256").hexdigest()
    return _HASHES[key]


class _Unit:
    """One FMU's content, loaded once per process: its model description (validated first, so
    nothing damaged reaches fmpy's extraction) and, from the first instance on, its extraction folder."""

    def __init__(self, path, digest):
        self.digest = digest
        self.description = read_description(path)
        self.variables = {v.name: v for v in self.description.modelVariables}
        self._unzipped = None
        self.live = 0                          # instances not freed

    def folder(self, path):
        """The extraction folder, extracted from ``path`` (this content) on first use."""
        if self._unzipped is None:             # removed even after a SIGKILL (orchestrator.cosim.scratch)
            self._unzipped = extract(str(path), unzipdir=tempfile.mkdtemp(dir=scratch.watched_root()))
        return self._unzipped


def description(path: str | Path) -> ModelDescription:
    """fmpy's model description of the FMU at ``path`` (orchestrator.cosim.info.read_description),
    parsed once per process and content."""
    return _unit(path).description


def _unit(path):
    """The _Unit of the FMU at ``path``; FMUFileError (components.packaging.fmu_check) for a file that is not sound."""
    try:
        digest = content_hash(path)
    except OSError:
        read_description(path)                 # names the file and what is wrong with it
        raise
    if digest not in _UNITS:
        if not _EXIT:
            scratch.watched_root()
            atexit.register(_unload_all)       # after scratch's: runs before its folder goes
            _EXIT.append(_unload_all)
        _UNITS[digest] = _Unit(path, digest)
    return _UNITS[digest]


def _unload_all():
    """Free the idle instances and remove the extraction folders (at exit)."""
    for idle in list(_IDLE.values()):
        while idle:
            idle.pop().close()
    for unit in _UNITS.values():
        if unit._unzipped is not None:
            _forget_resources(unit._unzipped)
            shutil.rmtree(unit._unzipped, ignore_errors=True)
    _UNITS.clear()


def _forget_resources(unzipped):
    """pythonfmu's runtime puts the resources folder on sys.path at fmi2Instantiate and leaves it."""
    resources = os.path.join(str(unzipped), "resources")
    sys.path[:] = [p for p in sys.path if not p.startswith(resources)]


class Instance:
    """An instantiated co-simulation FMU.

    ``messages`` keeps the last (status, category, text) the FMU logged.
    ``logging`` turns FMI logging on, for event messages (CgLp resets,
    category logEvents). Our FMUs deliver errors with logging off as well,
    so it stays off otherwise: each reset message through fmpy's Python
    logger costs ~15 us. Only a pythonfmu FMU without our C front (built
    where no C compiler was found) drops errors with logging off, so it
    always logs.
    """

    fmu_class = FMU2Slave           # fmpy's class of this interface
    interface = "coSimulation"      # the modelDescription element naming the modelIdentifier

    def __init__(self, path: str | Path, name: str, parameters: Mapping[str, float] | None = None,
                 logging: bool = False) -> None:
        self.path, self.name = str(path), name
        self._unit = _unit(path)
        self.description, self.variables = self._unit.description, self._unit.variables
        self.messages = deque(maxlen=1000)
        self.logged = 0                    # messages kept so far (the deque forgets old ones)
        self.keep_events = logging
        self.failed = False                # an FMI call failed: never reused
        self._unzipped = self._unit.folder(path)
        self._key = self.serial = next(_KEYS)     # serial: this instance's, never another's (a kept plan's key)
        _LIVE[self._key] = weakref.ref(self)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.componentEnvironment = c_void_p(self._key)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(self._callbacks))
        self.fmu = self.fmu_class(guid=self.description.guid, unzipDirectory=self._unzipped,
                                  modelIdentifier=getattr(self.description, self.interface).modelIdentifier,
                                  instanceName=name)
        self._unit.live += 1
        try:
            self.call(self.fmu.instantiate, callbacks=self._callbacks,
                      loggingOn=logging or not self._delivers_errors_unlogged())
        except Exception:
            self.close()
            raise
        self.parameters = dict(parameters or {})
        self.set(self.parameters)

    @classmethod
    def acquire(cls, path: str | Path, name: str, parameters: Mapping[str, float] | None = None,
                logging: bool = False) -> Instance:
        """An instance as ``cls(path, name, parameters, logging)`` gives: a released one of the same
        FMU content, name and logging (reset when released) given ``parameters``, else a new one."""
        idle = _IDLE.get((cls, _unit(path).digest, name, bool(logging)))
        if not idle:
            return cls(path, name, parameters, logging)
        inst = idle.pop()
        inst.path, inst.parameters = str(path), dict(parameters or {})
        inst.messages.clear()
        try:
            inst.set(inst.parameters)
        except BaseException:
            inst.close()
            raise
        return inst

    def release(self) -> None:
        """End this run of the instance: reset it (fmi2Reset) and keep it for ``acquire``; one whose
        FMI calls failed, or whose reset fails, is freed (``close``)."""
        if self.fmu is None:
            return
        if not self.failed:
            try:
                self.call(self.fmu.reset)
            except FMUError:
                pass
        if self.failed:
            self.close()
            return
        _IDLE.setdefault((type(self), self._unit.digest, self.name, bool(self.keep_events)), []).append(self)

    def _delivers_errors_unlogged(self):
        """True unless this is a pythonfmu FMU without the C front (components/fmi/fmi2_shim.c)."""
        if not self.description.coSimulation.needsExecutionTool:
            return True
        return os.path.exists(os.path.join(str(self._unzipped), "binaries", "linux64", "pythonfmu-export.so"))

    def _log(self, status, category, message):
        category = (category or b"").decode(errors="replace")
        if category == "logEvents" and not self.keep_events:
            return
        self.messages.append((STATUS[status], category, _clean((message or b"").decode(errors="replace"))))
        self.logged += 1

    def call(self, function: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Run one fmpy call; on failure raise FMUError with the FMU's messages."""
        before = self.logged
        try:
            return function(*args, **kwargs)
        except Exception as exc:
            raise self.failure(str(exc), since=before) from None

    def failure(self, default: str, since: int | None = None) -> FMUError:
        """FMUError naming this instance and the reason it logged: the non-OK
        messages after message count ``since``, or the last one, or ``default``. The instance is
        not reused after it (``release``)."""
        self.failed = True
        recent = list(self.messages)
        if since is not None:
            recent = recent[len(recent) - min(self.logged - since, len(recent)):]
        else:
            recent = [m for m in recent if m[0] != "OK"][-1:]
        reason = " | ".join(m for s, _, m in recent if s != "OK") or default
        return FMUError(reason if reason.startswith(self.name) else f"{self.name}: {reason}")

    def variable(self, name: str) -> ModelVariable:
        """The model variable ``name``, or FMUError listing the ones there are."""
        try:
            return self.variables[name]
        except KeyError:
            raise FMUError(f"{self.name}: no variable '{name}' in {self.description.modelName} "
                           f"(has: {', '.join(self.variables)})") from None

    def vr(self, name: str) -> int:
        return self.variable(name).valueReference

    def set(self, values: Mapping[str, float]) -> None:
        """Set variables by name; types follow the model description. Consecutive variables of one type go in
        one fmi2Set call, in their order (an FMU sets a call's values one after the other: a run's 60 parameters
        in 6 calls instead of 60); a name the FMU does not have fails before any value is set."""
        setters = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean}
        runs = []                                 # [type, value references, values]
        for name, value in values.items():
            var = self.variable(name)
            if not runs or runs[-1][0] != var.type:
                runs.append((var.type, [], []))
            runs[-1][1].append(var.valueReference)
            runs[-1][2].append(value)
        for kind, references, given in runs:
            self.call(setters[kind], references, given)

    def get(self, name: str) -> float:
        var = self.variable(name)
        getter = {"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                  "Boolean": self.fmu.getBoolean}[var.type]
        return self.call(getter, [var.valueReference])[0]

    def initialize(self, start_time: float = 0.0) -> None:
        self.call(self.fmu.setupExperiment, startTime=start_time)
        self.call(self.fmu.enterInitializationMode)
        self.call(self.fmu.exitInitializationMode)

    def step(self, t: float, h: float) -> None:
        self.call(self.fmu.doStep, t, h)

    def close(self) -> None:
        """Terminate (if possible) and free the instance (the FMU stays loaded for the next)."""
        fmu, self.fmu = getattr(self, "fmu", None), None
        if fmu is not None:
            try:
                fmu.terminate()
            except Exception:
                pass
            try:
                fmu.freeInstance()
            except Exception:
                pass
            self._unit.live -= 1
            if not self._unit.live:
                _forget_resources(self._unzipped)
        _LIVE.pop(getattr(self, "_key", None), None)

    def __enter__(self) -> Instance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
