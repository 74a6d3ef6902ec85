"""The exported SSPs in libcosim and ecos reproduce our Jacobi master.

Reference: the orchestrator's master in mode="jacobi" with junctions=False
(Sum FMUs, as in the SSP), the paper's experiment (30 Hz, hysteresis on,
sensor noise 1e-4 V, seed 0) and plant.y at every 1e-4 s step over 0.2 s.
For rdob1 we use the variant 'rdob1-gamma0.9' over 0.2 s, and the published
rdob1 over [0, 13 ms]: our Jacobi run leaves its bound at 13.1 ms, and the
engines have no bound.

Accounting (orchestrator/engines.py): the engines propagate initial values
before the first step, and our Jacobi master does not. The plant's noise
sample at t = 0 therefore reaches the first step's inputs in the engines
(differences of 0.07-23 % without accounting) but not in ours. Giving each
engine our inputs for the first step (``initial_inputs``) leaves ~1e-12.
That residue is explained in test_residue_is_parameter_text_and_step_rounding.
"""
import numpy as np
import pytest

from components import paper
from orchestrator.engines import HINTS, read_ssd, require, run_ecos, run_libcosim
from orchestrator.master import CoSimulation
from orchestrator.run import DEFAULTS, ensure_fmus, experiment_overrides, resolve, run
from orchestrator.ssp import export_ssp

CASES = {"hinf": 0.2, "dob": 0.2, "rdob1-gamma0.9": 0.2, "rdob1": 0.013}   # topology: stop time [s]
TOL = 1e-9
RUNNERS = {"libcosim": run_libcosim, "ecos": run_ecos}


@pytest.fixture(params=list(RUNNERS))
def engine(request):
    try:
        require(request.param)
    except ImportError as exc:
        pytest.skip(str(exc))
    return RUNNERS[request.param]


def jacobi(topology, fmu_dir, stop_time, overrides=None):
    """Our Jacobi master with Sum FMUs, as orchestrator.run sets it up; all ports."""
    topo, extra = resolve(topology, overrides)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], DEFAULTS["noise"],
                                  DEFAULTS["hysteresis"], DEFAULTS["seed"], extra)
    sim = CoSimulation(topo, ensure_fmus(fmu_dir), mode="jacobi", junctions=False, overrides=params)
    try:
        raw, status = sim.run(stop_time, step=paper.TS, bound=10 * paper.AMPLIFIER_LIMIT)
    finally:
        sim.close()
    assert status["status"] == "ok", status
    # What our Jacobi master put on every input at t = 0: each source's output
    # read before any input was set.
    raw["initial_inputs"] = {dst: raw[src][0] for src, dst in topo.connections}
    return raw


@pytest.fixture(scope="module")
def cases(fmus, tmp_path_factory):
    """{topology: (ssp path, our Jacobi run)}, exported with the experiment's defaults."""
    fmu_dir = next(iter(fmus.values())).parent
    out = tmp_path_factory.mktemp("ssp")
    made = {}
    for topology, stop in CASES.items():
        ssp = export_ssp(topology, out / f"{topology}.ssp", stop_time=stop, fmu_dir=fmu_dir)
        made[topology] = ssp, jacobi(topology, fmu_dir, stop)
    # The reference is the orchestrator's own run: same plant.y as orchestrator.run.
    ours = run("hinf", stop_time=CASES["hinf"], master="jacobi", junctions=False, fmu_dir=fmu_dir)
    np.testing.assert_array_equal(ours.signals["y"], made["hinf"][1]["plant.y"])
    return made


def relative(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.parametrize("topology", list(CASES))
def test_engine_matches_our_jacobi(engine, cases, topology):
    ssp, ours = cases[topology]
    n = len(ours["time"])
    accounted = engine(ssp, CASES[topology], initial_inputs=ours["initial_inputs"])
    assert len(accounted["plant.y"]) == n
    np.testing.assert_allclose(accounted["time"], ours["time"], rtol=0, atol=1e-12)
    assert relative(accounted["plant.y"], ours["plant.y"]) < TOL
    # Without the accounting the engine's propagated start shows: the same
    # trajectory is not reproduced (noise sample 0 reached the first inputs).
    plain = engine(ssp, CASES[topology])
    assert plain["plant.y"][0] == ours["plant.y"][0]              # t = 0: the same noise sample
    assert relative(plain["plant.y"], ours["plant.y"]) > 1e-4


def test_residue_is_parameter_text_and_step_rounding(fmus, cases, tmp_path):
    """The ~1e-12 left after the accounting has two causes, both removable:
    the SSP binds the start values of modelDescription.xml, which pythonfmu
    writes with 16 significant digits (a[1] = -2.6237899999999996 inside
    the controller, "-2.62379" in the file); and libcosim's step
    h = t_{k+1} - t_k in doubles is not exactly 1e-4. Give our run the
    SSP's values and ecos is bit-identical; also make the step a binary
    fraction (2**-9 s, all Ts with it) and libcosim is bit-identical too."""
    fmu_dir = next(iter(fmus.values())).parent
    ssp, _ = cases["rdob1-gamma0.9"]
    values = ssp_values(ssp)
    ours = jacobi("rdob1-gamma0.9", fmu_dir, CASES["rdob1-gamma0.9"], overrides=values)
    for name, runner in RUNNERS.items():
        try:
            require(name)
        except ImportError:
            continue
        got = runner(ssp, CASES["rdob1-gamma0.9"], initial_inputs=ours["initial_inputs"])["plant.y"]
        if name == "ecos":
            np.testing.assert_array_equal(got, ours["plant.y"])
        else:
            assert relative(got, ours["plant.y"]) < 1e-10            # libcosim's h rounding
    try:
        require("libcosim")
    except ImportError as exc:
        pytest.skip(str(exc))
    h = 2.0 ** -9
    topo, _ = resolve("hinf")
    ts = {name: {"Ts": h} for name, block in topo.blocks.items() if block.model != "PiezoPlant"}
    binary = export_ssp("hinf", tmp_path / "binary.ssp", stop_time=100 * h, fmu_dir=fmu_dir, overrides=ts)
    values = ssp_values(binary)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], DEFAULTS["noise"],
                                  DEFAULTS["hysteresis"], DEFAULTS["seed"], values)
    sim = CoSimulation(topo, ensure_fmus(fmu_dir), mode="jacobi", junctions=False, overrides=params)
    try:
        raw, status = sim.run(100 * h, step=h, bound=1e9)
    finally:
        sim.close()
    got = run_libcosim(binary, 100 * h, step=h,
                       initial_inputs={dst: raw[src][0] for src, dst in topo.connections})
    np.testing.assert_array_equal(got["plant.y"], raw["plant.y"])


def ssp_values(ssp):
    """{instance: {parameter: value}} bound in an .ssp."""
    convert = {"Real": float, "Integer": int, "Boolean": lambda text: text == "true"}
    values = {}
    for parameters in read_ssd(ssp)[2].values():
        for port, (kind, text) in parameters.items():
            instance, name = port.split(".", 1)
            values.setdefault(instance, {})[name] = convert[kind](text)
    return values


def test_missing_engine_says_how_to_install(monkeypatch):
    import builtins
    real_import = builtins.__import__

    def no_engines(name, *args, **kwargs):
        if name.split(".")[0] in ("libcosimpy", "ecospy"):
            raise ImportError(f"No module named '{name}'")
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, "__import__", no_engines)
    for engine, runner in RUNNERS.items():
        with pytest.raises(ImportError, match="pip install"):
            runner("unused.ssp", 0.1)
        with pytest.raises(ImportError) as info:
            require(engine)
        assert HINTS[engine] in str(info.value)
