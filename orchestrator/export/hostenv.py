"""``rdob host-env``: the environment a non-Python FMI host needs for these FMUs.

pythonfmu's runtime (``binaries/linux64/pythonfmu-export.so``) calls the
Python C API but does not link libpython: it expects the host process to
have it loaded. fmpy and the orchestrator run inside Python, so they do;
ecos, libcosim's ``cosim`` CLI, OMSimulator or a C program do not. For
those, on Linux:

* ``LD_PRELOAD`` the interpreter's shared libpython (sysconfig's LIBDIR /
  INSTSONAME of the Python that has numpy and scipy);
* ``PYTHONHOME`` its installation prefix, so that the embedded interpreter
  finds the standard library (without it: ``No module named 'math'``);
* ``PYTHONPATH`` the site-packages of this environment (a venv is not seen
  by an embedded interpreter), so that the FMUs' code imports this numpy
  and scipy.

On Windows pythonfmu's ``pythonfmu-export.dll`` imports ``python3.dll``,
which Windows finds on ``PATH``: the interpreter's folder goes on PATH.
"""
from __future__ import annotations

import os
import site
import sys
import sysconfig
from collections.abc import Mapping
from pathlib import Path

FORMATS = ("sh", "env", "cmd")


class HostEnvError(Exception):
    """This interpreter cannot host the FMUs (e.g. no shared libpython)."""


def libpython() -> Path:
    """Path of this interpreter's shared libpython (Linux/macOS)."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        raise HostEnvError(
            f"{sys.executable} is built without a shared libpython (Py_ENABLE_SHARED = 0); "
            f"use a Python built with --enable-shared (distribution packages, pyenv with "
            f"PYTHON_CONFIGURE_OPTS=--enable-shared, conda)")
    names = [sysconfig.get_config_var(k) for k in ("INSTSONAME", "LDLIBRARY")]
    dirs = [sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")]
    multiarch = sysconfig.get_config_var("MULTIARCH")
    if multiarch:
        dirs.append(os.path.join(sysconfig.get_config_var("LIBDIR") or "", multiarch))
    for d in dirs:
        for name in names:
            if d and name and (Path(d) / name).is_file():
                return Path(d) / name
    raise HostEnvError(f"no shared libpython ({' or '.join(n for n in names if n)}) in "
                       f"{', '.join(d for d in dirs if d)}")


def python_path() -> list[str]:
    """site-packages folders of this environment, then where numpy/scipy/pythonfmu live."""
    entries = []
    for d in site.getsitepackages() + [os.path.dirname(p) for p in _package_dirs()]:
        d = str(Path(d).resolve())
        if d not in entries and Path(d).is_dir():
            entries.append(d)
    return entries


def _package_dirs():
    import importlib.util
    dirs = []
    for name in ("numpy", "scipy", "pythonfmu"):
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            raise HostEnvError(f"{name} is not installed for {sys.executable}; the FMUs import it")
        dirs.append(list(spec.submodule_search_locations)[0])
    return dirs


def python_home() -> str:
    """PYTHONHOME: prefix[:exec_prefix] of the base installation (not the venv)."""
    prefix, exec_prefix = sys.base_prefix, sys.base_exec_prefix
    return prefix if prefix == exec_prefix else f"{prefix}{os.pathsep}{exec_prefix}"


def host_env(platform: str | None = None) -> dict[str, str]:
    """{variable: value} that a non-Python host needs to run the FMUs."""
    platform = platform or sys.platform
    env = {}
    if platform.startswith("win"):
        env["PATH"] = os.pathsep.join([sys.base_prefix, "%PATH%"])
    else:
        env["LD_PRELOAD" if platform != "darwin" else "DYLD_INSERT_LIBRARIES"] = str(libpython())
    env["PYTHONHOME"] = python_home()
    env["PYTHONPATH"] = os.pathsep.join(python_path())
    return env


def _sh_quote(value):
    return "'" + value.replace("'", "'\"'\"'") + "'"


def format_env(env: Mapping[str, str], fmt: str = "sh") -> str:
    """Lines for a shell (``sh``: export K='v'), an env file (``env``: K=v) or cmd.exe."""
    if fmt not in FORMATS:
        raise ValueError(f"format '{fmt}' is not one of {', '.join(FORMATS)}")
    lines = []
    for key, value in env.items():
        if fmt == "sh":
            if key == "PATH":
                value = value.replace("%PATH%", "$PATH")
                lines.append(f'export PATH="{value}"')
            else:
                lines.append(f"export {key}={_sh_quote(value)}")
        elif fmt == "cmd":
            lines.append(f"set {key}={value}")
        else:
            lines.append(f"{key}={value.replace('%PATH%', os.environ.get('PATH', ''))}")
    return "\n".join(lines)
