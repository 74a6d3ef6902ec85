"""FMI Cross-Check files for the built FMUs (``rdob build --cross-check``).

Layout and formats follow the FMI Cross-Check rules (modelica/fmi-cross-check,
FMI-CROSS-CHECK-RULES.md, sections 9.1.4-9.1.5 and appendix B)::

    <out>/cross-check/fmus/2.0/cs/linux64/rdob-cosim/<version>/<Model>/
        <Model>.fmu        the FMU, as built
        <Model>_in.csv     input signals (FMUs with inputs)
        <Model>_ref.csv    reference outputs
        <Model>_ref.opt    StartTime, StopTime, StepSize, RelTol, OutputIntervalLength
        README.md          what the reference is and how it was computed

so that ``python -m fmpy.cross_check.validate_vendor_repo <out>/cross-check``
checks the files. Every FMU runs with its default parameters (the rules have
no way to pass others). The reference is fmpy.simulate_fmu of the FMU with
the communication step and output interval both StepSize = Ts = 1e-4 s and
the inputs of _in.csv, one row per communication point (see README_TEXT for
what that means for the discrete blocks).
"""
from __future__ import annotations

import math
import platform
import shutil
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path

import numpy as np

from components.model import paper

TOOL = "rdob-cosim"
STEP = paper.TS
REL_TOL = 1e-9
FMI_DIR = Path("fmus", "2.0", "cs", "linux64")


def _tool_version():
    try:
        return metadata.version(TOOL)
    except metadata.PackageNotFoundError:
        return "0.0.0"


def _time(stop):
    """The communication points k*StepSize, computed as fmpy computes them."""
    return np.array([k * STEP for k in range(int(round(stop / STEP)) + 1)])


def _chirp(t, f0, f1, amplitude):
    """Linear chirp f0 -> f1 over [0, t[-1]], phase offset so no sample is exactly 0."""
    T = t[-1]
    return amplitude * np.sin(2 * math.pi * (f0 * t + (f1 - f0) * t * t / (2 * T)) + 0.3)


def _random_levels(t, hold, amplitude, seed):
    """Random steps: a new uniform level in [-amplitude, amplitude] every ``hold`` samples."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(-amplitude, amplitude, size=len(t) // hold + 1)
    return levels[np.arange(len(t)) // hold]


# model -> (stop time [s], {input: values on the time grid} or None, description for the README)
def reference_inputs(model: str) -> tuple[float, dict[str, np.ndarray] | None, str]:
    """(stop_time, {input name: array over _time(stop_time)} or None, text) of one model."""
    if model == "PiezoPlant":
        t = _time(0.2)
        return 0.2, {"u": 100.0 * np.sin(2 * math.pi * 10.0 * t)}, (
            "u: 100 V sine at 10 Hz, two periods (0.2 s), from u = 0 at t = 0. Default parameters: "
            "Bouc-Wen hysteresis on, +-350 V saturation (not reached), sensor noise std 1e-4 V with "
            "seed 0. The noise is part of y and deterministic (the counter-based SplitMix64 + Box-Muller "
            "stream of the seed, docs/components.md, 'Sensor noise'), so y "
            "is reproducible with this FMU; `displacement` and `h` carry no noise.")
    if model == "HinfController":
        t = _time(0.1)
        return 0.1, {"u": _chirp(t, 10.0, 2000.0, 0.01)}, (
            "u: linear chirp 10 Hz -> 2 kHz over 0.1 s, amplitude 0.01 V (a tracking error of "
            "50 nm), phase 0.3 rad.")
    if model == "LinearFilter":
        t = _time(0.1)
        return 0.1, {"u": _chirp(t, 10.0, 2000.0, 1.0), "u_b": _random_levels(t, 50, 1.0, seed=4)}, (
            "u: linear chirp 10 Hz -> 2 kHz over 0.1 s, amplitude 1 V, phase 0.3 rad; u_b: random "
            "steps (new level in [-1, 1] V every 5 ms). With the default parameters F = Q "
            "(eq. Q-filter) and F_b = 0, so u_b does not reach y.")
    if model == "CgLp":
        t = _time(0.05)
        return 0.05, {"u": np.sin(2 * math.pi * 100.0 * t + 0.3), "u_reset": _random_levels(t, 25, 1.0, seed=5)}, (
            "u: 1 V sine at 100 Hz, five periods (0.05 s), phase 0.3 rad so that no sample is "
            "exactly zero. Each sign change is a reset: reset_count climbs to 10. u_reset: random "
            "steps (new level in [-1, 1] V every 2 ms), which the default trigger ignores "
            "(external_reset = false). Default parameters: config-1 CgLp, full reset (gamma = 0).")
    if model == "Sum":
        t = _time(0.05)
        zero = np.zeros_like(t)
        return 0.05, {"u1": 0.5 * np.sin(2 * math.pi * 50.0 * t), "u2": _random_levels(t, 37, 1.0, seed=2),
                      "u3": zero, "u4": zero}, (
            "u1: 0.5 V sine at 50 Hz; u2: random steps (new level in [-1, 1] V every 3.7 ms); "
            "u3 = u4 = 0. Default signs +1, -1, 0, 0: y = u1 - u2.")
    if model == "Reference":
        return 0.1, None, "No inputs; default parameters: 0.2 V sine at 30 Hz (three periods)."
    raise ValueError(f"no cross-check input defined for model '{model}'")


README_TEXT = """# {model} (rdob-cosim {version})

{description}

{kind}

## Input

{inputs}

## How the reference was computed

    fmpy.simulate_fmu("{model}.fmu", start_time=StartTime, stop_time=StopTime,
                      step_size=StepSize, output_interval=StepSize,
                      input=fmpy.util.read_csv("{model}_in.csv"))

fmpy {fmpy_version}, default parameters, StepSize = Ts = 1e-4 s (the FMU's
sampling period; the discrete blocks refuse steps that are not multiples of
it). `output_interval` must be given: fmpy otherwise doubles the interval until
at most 1000 steps remain, and a discrete block would then see every other
sample only.

- The _in.csv has one row per communication point t_k = k*StepSize. Before
  doStep(t_k, StepSize) fmpy sets the inputs at t_k: the FMU's discrete inputs
  (variability discrete: every block but PiezoPlant) are sample-and-hold (the
  last row with time <= t_k), the plant's continuous input is interpolated
  linearly, which at a grid point is that row. Every block therefore sees
  exactly the sample u(t_k) and holds it over the step.
- Row 0 of _ref.csv is read after initialisation with u(t_0) set. Row k >= 1 is
  read right after doStep(t_(k-1)), before u(t_k) is set: an output with direct
  feedthrough (HinfController, LinearFilter, CgLp, Sum, PiezoPlant.h) is its
  left limit C x_k + D u_(k-1) for the inputs held over the step. A master that
  sets u(t_k) before reading gets C x_k + D u_k instead.
- Pass criterion used by rdob-cosim's tests: every signal within
  RelTol * max|reference| of the reference at every row (fmpy reproduces it
  exactly).
"""


def _write_csv(path, t, columns):
    """A CSV by the cross-check rules: quoted names, time first, C float literals."""
    names = ["time"] + list(columns)
    lines = [",".join(f'"{n}"' for n in names)]
    for k, tk in enumerate(t):
        lines.append(",".join(repr(float(v)) for v in [tk] + [columns[n][k] for n in columns]))
    Path(path).write_text("\n".join(lines) + "\n")


def _structured(t, columns):
    dtype = [("time", np.float64)] + [(name, np.float64) for name in columns]
    signals = np.zeros(len(t), dtype=dtype)
    signals["time"] = t
    for name, values in columns.items():
        signals[name] = values
    return signals


def _kind(md):
    """What the FMU needs from its importer, by its kind."""
    if md.coSimulation.needsExecutionTool:
        python = f"tested with {platform.python_implementation()} {platform.python_version()}"
        return ("FMI 2.0 co-simulation FMU built by rdob-cosim (`rdob build --cross-check`) with\n"
                "pythonfmu 0.7.0. It runs Python code: the importing process needs a CPython\n"
                f"({python}) with numpy and scipy, and on Linux libpython loaded (LD_PRELOAD,\n"
                "PYTHONHOME and PYTHONPATH; `rdob host-env` prints them).")
    return ("Self-contained FMI 2.0 co-simulation FMU built by rdob-cosim from C\n"
            "(`rdob build --native --cross-check`): its binaries need only libc and libm, and\n"
            "sources/ holds the C sources for a build on another platform.")


def write_model(fmu_path: str | Path, root: str | Path) -> Path:
    """Write one FMU's cross-check folder under ``root`` (the cross-check repository root)."""
    import fmpy
    from fmpy import read_model_description, simulate_fmu
    from fmpy.util import write_csv

    fmu_path = Path(fmu_path)
    model = read_model_description(str(fmu_path)).modelName
    version = _tool_version()
    folder = Path(root) / FMI_DIR / TOOL / version / model
    folder.mkdir(parents=True, exist_ok=True)
    fmu_copy = folder / f"{model}.fmu"
    shutil.copyfile(fmu_path, fmu_copy)
    stop, inputs, description = reference_inputs(model)
    t = _time(stop)
    signals = None
    if inputs:
        _write_csv(folder / f"{model}_in.csv", t, inputs)
        signals = _structured(t, inputs)
    opt = {"StartTime": 0.0, "StopTime": stop, "StepSize": STEP, "RelTol": REL_TOL,
           "OutputIntervalLength": STEP}
    (folder / f"{model}_ref.opt").write_text("".join(f"{k}, {v!r}\n" for k, v in opt.items()))
    result = simulate_fmu(str(fmu_copy), start_time=0.0, stop_time=stop, step_size=STEP,
                          output_interval=STEP, input=signals)
    write_csv(str(folder / f"{model}_ref.csv"), result)
    md = read_model_description(str(fmu_copy))
    (folder / "README.md").write_text(README_TEXT.format(
        model=model, version=version, description=md.description or "",
        inputs=description, fmpy_version=fmpy.__version__, kind=_kind(md)))
    return folder


def write_all(fmu_paths: Iterable[str | Path], out_dir: str | Path) -> list[Path]:
    """Cross-check folders of every FMU into ``<out_dir>/cross-check``; returns the folders."""
    root = Path(out_dir) / "cross-check"
    return [write_model(path, root) for path in fmu_paths]
