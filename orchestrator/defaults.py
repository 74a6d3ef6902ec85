"""The experiment's defaults, in one place: ``rdob run``, ``rdob export-ssp``, the
report and the Python API all take them from here (the paper's values from
components.model.paper, the statuses' bounds from orchestrator.observer.outcome)."""
from components.model import paper

from .observer.outcome import RUNAWAY_BOUND_V

DEFAULTS = dict(stop_time=1.0, ref_freq=paper.REFERENCE_FREQUENCY, ref_amp=paper.REFERENCE_AMPLITUDE,
                noise=paper.SENSOR_NOISE_STD, hysteresis=True, seed=0, master="gauss-seidel", step=paper.TS,
                bound=RUNAWAY_BOUND_V, interface="cs", rtol=1e-9, atol=1e-12)
"""Section 5.7's experiment (Results) for 1 s: 30 Hz reference of 0.2 V = 1 um, 0.5 nm sensor noise,
hysteresis on, seed 0, Gauss-Seidel at 10 kHz; the runaway bound [V]; co-simulation (the
Model Exchange loop's DOP853 tolerances, orchestrator.cosim.me_master)."""

KINDS = ("native", "pythonfmu")
KIND = "native"
"""The FMUs every rdob command builds and runs unless --kind says otherwise: the self-contained C ones
in <fmu-dir>/native (the same numbers to the bit as the pythonfmu ones in <fmu-dir>, and faster).
orchestrator.run's Kind, for Python callers, keeps the pythonfmu kind unless native=True."""
