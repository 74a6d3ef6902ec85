"""One FMU instance, addressed by variable name (a thin layer over fmpy).

Loads and validates the archive, instantiates it with a logger that keeps
the FMU's messages, sets parameters by name and turns FMI failures into
``FMUError`` carrying the FMU's own last message.
"""
from __future__ import annotations

import itertools
import os
import re
import shutil
import sys
import weakref
from collections import deque
from collections.abc import Callable, Mapping
from ctypes import byref, c_void_p
from typing import TYPE_CHECKING, Any

from fmpy import extract
from fmpy.fmi2 import (FMU2Slave, calloc, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, free)
from fmpy.logging import addLoggerProxy

from .info import read_description

if TYPE_CHECKING:
    from pathlib import Path

    from fmpy.model_description import ModelVariable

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
        self.description = read_description(path)
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.messages = deque(maxlen=1000)
        self.logged = 0                    # messages kept so far (the deque forgets old ones)
        self.keep_events = logging
        self._unzipped = extract(self.path)
        self._key = next(_KEYS)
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
        try:
            self.call(self.fmu.instantiate, callbacks=self._callbacks,
                      loggingOn=logging or not self._delivers_errors_unlogged())
        except Exception:
            self.close()
            raise
        self.parameters = dict(parameters or {})
        self.set(self.parameters)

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
        messages after message count ``since``, or the last one, or ``default``."""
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
        """Set variables by name; types follow the model description."""
        for name, value in values.items():
            var = self.variable(name)
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean}[var.type]
            self.call(setter, [var.valueReference], [value])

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
        """Terminate (if possible), free the instance and delete the unzipped copy."""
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
        # pythonfmu's runtime puts the resources folder on sys.path and leaves it
        resources = os.path.join(str(self._unzipped), "resources")
        sys.path[:] = [p for p in sys.path if not p.startswith(resources)]
        shutil.rmtree(self._unzipped, ignore_errors=True)
        _LIVE.pop(getattr(self, "_key", None), None)

    def __enter__(self) -> Instance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
