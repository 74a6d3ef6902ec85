"""SIGINT and SIGTERM end a run cleanly instead of landing inside FMU code.

``install()`` (rdob run) replaces Python's KeyboardInterrupt by a flag: a
signal is only noted, and the run ends at its next check
(``check()``: the streaming sink checks at every chunk of 1000 steps, the
command between runs), never in the middle of an FMI call. The run then
keeps what it has (status 'interrupted', its pair of files written) and
the command exits 130 (SIGINT) or 143 (SIGTERM). A second SIGINT raises
KeyboardInterrupt at once, for a run that no longer reaches a check.

In the ``rdob`` process itself (``cli.entry``) what install() sets up stays
to the end (``keep_installed()``), and once the exit code is known the
signals are ignored (``ignore()``): a late one has nothing left to
interrupt, and must neither kill the exit handlers that remove the FMU
extraction folders nor end the process by SIGINT instead of its exit code.
"""
from __future__ import annotations

import os
import signal
from collections.abc import Callable
from typing import TYPE_CHECKING, NoReturn

if TYPE_CHECKING:
    from types import FrameType

EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}
_received = []                 # names of the signals received since install()
_kept = False                  # True once keep_installed(): restore() leaves the handlers in place


class Interrupted(Exception):
    """A run was ended by a signal; ``signal`` is its name."""

    def __init__(self, name: str) -> None:
        super().__init__(f"interrupted by {name}")
        self.signal = name


def _note(signum, frame):
    name = signal.Signals(signum).name
    if name == "SIGINT" and "SIGINT" in _received:
        raise KeyboardInterrupt
    _received.append(name)


def while_starting() -> None:
    """In the rdob process while the command line's modules import (numpy and the parser's own, 0.1 s):
    SIGINT or SIGTERM ends it at once with one line and exit 130 or 143. Nothing has run and
    nothing is to keep; a KeyboardInterrupt there would print a traceback from inside an import."""
    def stop(signum: int, frame: FrameType | None) -> NoReturn:
        name = signal.Signals(signum).name
        os.write(2, f"rdob: interrupted by {name} while starting\n".encode())
        os._exit(EXIT_CODES[name])
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)


def started() -> None:
    """The command's modules are imported: SIGINT raises KeyboardInterrupt again (which the
    command turns into one line and exit 130) and SIGTERM has its default action, until
    ``install()`` notes them instead."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def install() -> Callable[[], None]:
    """Note SIGINT and SIGTERM instead of acting on them; returns a function that restores the handlers."""
    previous = {s: signal.signal(s, _note) for s in (signal.SIGINT, signal.SIGTERM)}
    _received.clear()

    def restore() -> None:
        for s, handler in () if _kept else previous.items():
            signal.signal(s, handler)
    return restore


def keep_installed() -> None:
    """From now on, restore() keeps install()'s handlers (the command's own process, up to ignore())."""
    global _kept
    _kept = True


def ignore() -> None:
    """Ignore SIGINT and SIGTERM from now on: the process is exiting with a known code.

    SIG_IGN, unlike a Python handler, is not reset to SIG_DFL by the interpreter's finalization."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


def received() -> str | None:
    """The first signal received since install(), or None."""
    return _received[0] if _received else None


def check() -> None:
    """Raise Interrupted if a signal was received."""
    if _received:
        raise Interrupted(_received[0])
