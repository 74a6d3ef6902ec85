"""The C test hosts tests/hosts/fmi2_host.c (and fmi3_host.c): build them, write their job files, read their output.

Shared by tests/test_hosts.py (pythonfmu FMUs under a C host), tests/test_native_hosts.py
(self-contained C FMUs: empty environment, and the Windows DLLs under wine) and tests/test_c_host_me.py
(Model Exchange, FMU state round trips, allocations counted); fmi3_host.c by tests/test_c_host_fmi3.py. The job
keys: tests/hosts/host_common.h.
"""
import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from components.packaging.fmu_check import FMI3_LIBRARY_SUFFIXES, LIBRARY_SUFFIXES
from helpers import H     # [s] the communication step of the Model Exchange jobs

HOSTS = Path(__file__).parent / "hosts"
SOURCE = HOSTS / "fmi2_host.c"
HOST_SOURCES = {2: HOSTS / "fmi2_host.c", 3: HOSTS / "fmi3_host.c"}
"""The C host of each FMI version."""
FOLDERS = {2: ("darwin64", "linux64", "win64"),
           3: ("aarch64-darwin", "aarch64-linux", "x86_64-darwin", "x86_64-linux", "x86_64-windows")}
"""The binaries/ folders of every platform an FMU is built for, per FMI version, sorted."""
FORMATS = {"x86_64-linux": "ELF 64-bit LSB shared object, x86-64", "linux64": "ELF 64-bit LSB shared object, x86-64",
           "aarch64-linux": "ELF 64-bit LSB shared object, ARM aarch64",
           "x86_64-windows": "PE32+ executable (DLL)", "win64": "PE32+ executable (DLL)",
           "x86_64-darwin": "Mach-O 64-bit x86_64 dynamically linked shared library",
           "aarch64-darwin": "Mach-O 64-bit arm64 dynamically linked shared library",
           "darwin64": "Mach-O universal binary with 2 architectures: [x86_64"}
"""What `file` says of each platform's binary (its beginning)."""


def fmi_headers():
    import fmpy
    return Path(fmpy.__file__).parent / "c-code"


def build_host(folder, compiler=None, windows=False, source=SOURCE):
    """Compile the host ``source`` (fmi2_host.c) into ``folder``; skips the test when there is no such
    compiler. The Linux host exports its malloc, calloc, realloc and free (alloc_count.h) to the FMU."""
    if windows:
        cc = shutil.which(compiler or "x86_64-w64-mingw32-gcc")
        if cc is None:
            pytest.skip("no x86_64-w64-mingw32-gcc to build the Windows test host")
        out = Path(folder) / f"{Path(source).stem}.exe"
        flags = ["-static"]                      # no mingw runtime DLLs needed beside it
    else:
        cc = shutil.which(compiler or os.environ.get("CC", "cc"))
        if cc is None:
            pytest.skip("no C compiler (cc) to build the test host")
        out = Path(folder) / Path(source).stem
        flags = ["-rdynamic", "-ldl"]
    proc = subprocess.run([cc, "-O1", "-Wall", "-I", str(fmi_headers()), "-I", str(HOSTS), str(source), "-o", str(out),
                           *flags, "-lm"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


class Unzipped:
    """An FMU extracted into a folder: binaries, resources URI, GUID (FMI 3.0: instantiation token), value
    references; FMI 2.0 or 3.0."""

    def __init__(self, fmu, folder):
        self.fmu = Path(fmu)
        self.folder = Path(folder)
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(folder)
        self.md = read_model_description(str(fmu))
        self.model = self.md.coSimulation.modelIdentifier
        self.guid = self.md.guid
        self.vrs = {v.name: v.valueReference for v in self.md.modelVariables}
        real = ("Real", "Float64")                                  # FMI 2.0, FMI 3.0
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input" and v.type in real]
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output" and v.type in real]

    def binary(self, platform="linux64"):
        ext = {**LIBRARY_SUFFIXES, **FMI3_LIBRARY_SUFFIXES}[platform]     # linux64, ..., x86_64-linux, ...
        return self.folder / "binaries" / platform / f"{self.model}{ext}"

    @property
    def resources(self):
        return (self.folder / "resources").as_uri()


def unzip_all(fmus, tmp_path_factory, tag, models=None):
    """model -> Unzipped of ``fmus[model]`` (every model, or those of ``models``), each in a folder of its own."""
    return {model: Unzipped(fmus[model], tmp_path_factory.mktemp(f"{model}-{tag}")) for model in models or fmus}


def wine_path(path):
    """A Linux path as wine's Z: drive sees it."""
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")


def write_job(path, library, resources, guid, inputs=(), outputs=(), u=None, steps=1000, step=1e-4,
              repeat=1, strict=True, null="fail", logging=False, parameters=(), switches=(), **keys):
    """A job file for the host. ``inputs``/``outputs``: value references; ``u``: rows of input
    values per step (the last row is held), one row for constant inputs; ``parameters``: (value
    reference, value) of the Real parameters to set, ``switches`` those of the Boolean ones; ``keys``: the other
    job keys (interface, snapshot, states, indicators, substeps, interpolate, prefix; integers: value references)."""
    lines = [f"library {library}", f"resources {resources}", f"guid {guid}", f"steps {steps}",
             f"step {step!r}", f"repeat {repeat}", f"strict {int(bool(strict))}", f"null {null}",
             f"logging {int(bool(logging))}",
             "inputs " + " ".join(str(int(v)) for v in inputs),
             "outputs " + " ".join(str(int(v)) for v in outputs)]
    lines += [f"{key} " + (" ".join(str(int(v)) for v in value) if isinstance(value, (list, tuple)) else str(value))
              for key, value in keys.items()]
    lines += [f"parameter {int(vr)} {float(value)!r}" for vr, value in parameters]
    lines += [f"switch {int(vr)} {int(bool(value))}" for vr, value in switches]
    if inputs:
        rows = np.atleast_2d(np.asarray(u, dtype=float))
        assert rows.shape[1] == len(inputs), (rows.shape, inputs)
        lines += ["u " + " ".join(repr(float(x)) for x in row) for row in rows]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def run(host, job, env, timeout=120, command=()):
    """Run ``[*command, host, job]`` (command: e.g. ["wine"])."""
    return subprocess.run([*map(str, command), str(host), str(job)], env=env, capture_output=True,
                          text=True, timeout=timeout)


def outputs(stdout, repeat=None):
    """The "y R K v..." lines as an array (steps x outputs); of one repetition if ``repeat``."""
    rows = [line.split() for line in stdout.splitlines() if line.startswith("y ")]
    rows = [r for r in rows if repeat is None or int(r[1]) == repeat]
    return np.array([[float(x) for x in r[3:]] for r in rows])


def me_rows(stdout):
    """The "me P R K t values..." lines of a Model Exchange run: {pass: {K: [t, values...]}}, the Reals as
    floats (from %a, every bit), the Integers as floats too."""
    passes = {}
    for line in stdout.splitlines():
        if line.startswith("me "):
            _, p, _, k, *values = line.split()
            passes.setdefault(int(p), {})[int(k)] = [float.fromhex(v) if "x" in v else float(v) for v in values]
    return passes


def allocations(stdout):
    """{what: (allocations, frees)} of the "alloc WHAT A F" lines (what: a pass number or "control");
    None where the host has no counter (Windows)."""
    if "alloc unavailable" in stdout:
        return None
    return {line.split()[1]: (int(line.split()[2]), int(line.split()[3])) for line in stdout.splitlines()
            if line.startswith("alloc ")}


CTYPES_FMU = r'''
lib = ctypes.CDLL(so)
LOG = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)
seen = []
logger = LOG(lambda env, name, status, cat, msg: seen.append((status, msg.decode())))
class Callbacks(ctypes.Structure):
    _fields_ = [("logger", LOG), ("allocateMemory", c_void_p), ("freeMemory", c_void_p),
                ("stepFinished", c_void_p), ("componentEnvironment", c_void_p)]
cb = Callbacks(logger, None, None, None, None)
lib.fmi2Instantiate.restype = c_void_p
lib.fmi2Instantiate.argtypes = [c_char_p, c_int, c_char_p, c_char_p, POINTER(Callbacks), c_int, c_int]
'''
"""Lines a test's subprocess script runs after setting ``so``: the FMU's library as ``lib``, a
logger that appends (status, message) to ``seen``, callbacks ``cb``, fmi2Instantiate's types."""


# --- Model Exchange jobs (tests/test_c_host_me.py, tests/test_c_host_fmi3.py) ---------------------

STEPS = 600              # 60 ms: three CgLp resets after the snapshot
SNAPSHOT = 317           # the mid-run point of the round trip, between two resets
CGLP_FREQUENCY = 50.0    # [Hz] CgLp's u: a zero crossing every 10 ms


def inputs_of(fmu, steps=STEPS, step=H):
    """Rows of every input at t_k [its unit]: sines, none at a multiple of the sample rate; the plant's
    in volts; CgLp's u at CGLP_FREQUENCY (u_reset 0)."""
    if not fmu.inputs:
        return None
    t = np.arange(steps + 1) * step
    columns = [np.sin(2 * math.pi * (70.0 + 37.0 * i) * t + 0.3 * i) for i in range(len(fmu.inputs))]
    if fmu.model == "PiezoPlant":
        columns = [120.0 * np.sin(2 * math.pi * 150.0 * t) + 40.0 * np.sin(2 * math.pi * 900.0 * t)]
    if fmu.model == "CgLp":
        columns = [np.sin(2 * math.pi * CGLP_FREQUENCY * t) if n == "u" else 0.0 * t for n in fmu.inputs]
    return np.column_stack(columns)


def run_ok(host, job, env=None, command=()):
    proc = run(host, job, env={} if env is None else env, timeout=300, command=command)
    assert proc.returncode == 0, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    assert proc.stdout.rstrip().endswith("done")
    return proc.stdout


def text_rows(stdout, run):
    """{K: the row's text after "me P R"} of pass ``run``: the printed bits."""
    rows = {}
    for line in stdout.splitlines():
        if line.startswith(f"me {run} "):
            _, _, _, k, rest = line.split(" ", 4)
            rows[int(k)] = rest
    return rows


def sign_changes(u):
    """The resets of the zero-crossing trigger after each sample: the input's strict sign changed (a
    zero is no sign and keeps the last one)."""
    last, count, counts = 0.0, 0, []
    for value in u:
        sign = float(np.sign(value))
        if sign != 0.0:
            count += last != 0.0 and sign != last
            last = sign
        counts.append(count)
    return np.array(counts)


def host_rows(stdout: str, steps: int) -> list[str]:
    """The lines of every step's outputs ("y ..." of fmi2_host.c, "cs ..." of fmi3_host.c: every bit printed),
    ``steps`` of them."""
    found = [line for line in stdout.splitlines() if line.startswith(("y ", "cs "))]
    assert len(found) == steps, stdout[-2000:]
    return found


def run_host(command: list, job: str | Path, steps: int, env: dict[str, str] | None = None) -> list[str]:
    """Run a C host (``command`` then the job file) in a bare environment; its host_rows."""
    proc = subprocess.run([*map(str, command), str(job)], capture_output=True, text=True, timeout=600,
                          env=env or {"PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return host_rows(proc.stdout, steps)
