"""The exported SSPs in libcosim and ecos reproduce our Jacobi master, as exported.

Reference: the orchestrator's master in mode="jacobi" with junctions=False
(Sum FMUs, as in the SSP), the paper's experiment (30 Hz, hysteresis on,
sensor noise 1e-4 V, seed 0) and plant.y at every 1e-4 s step over 0.2 s.
For rdob1 we use the variant 'rdob1-gamma0.9' over 0.2 s, and the published
rdob1 over [0, 13 ms]: our Jacobi run leaves its bound at 13.1 ms, and the
engines have no bound.

Like both engines, our Jacobi master propagates the initial values before
its first step (orchestrator.cosim.initial_values), so nothing is adjusted here:
both engines give the same bits. libcosim's step h = t_{k+1} - t_k, computed
in doubles on its nanosecond clock, is 1e-4 s +- 1 ulp; the plant rounds a
step to 12 significant digits before choosing its propagator
(components.model.validation.snapped_step), so those steps give our bits too
(test_plant_ignores_last_bits_of_the_step checks the rounding alone).
"""
import numpy as np
import pytest

from components.model import paper
from orchestrator.export.engines import HINTS, require, run_ecos, run_libcosim
from orchestrator.cosim.initial_values import propagate
from orchestrator.cosim.fmu import Instance
from orchestrator.cosim.master import CoSimulation
from orchestrator.experiment import DEFAULTS, ensure_fmus, experiment_overrides, resolve, run
from orchestrator.export.ssp import export_ssp

CASES = {"hinf": 0.2, "dob": 0.2, "rdob1-gamma0.9": 0.2, "rdob1": 0.013}   # topology: stop time [s]
TOL = {"ecos": 0.0, "libcosim": 0.0}   # max |difference| / max |plant.y|
RUNNERS = {"libcosim": run_libcosim, "ecos": run_ecos}


@pytest.fixture(params=list(RUNNERS))
def engine(request):
    try:
        require(request.param)
    except ImportError as exc:
        pytest.skip(str(exc))
    return request.param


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
    theirs = RUNNERS[engine](ssp, CASES[topology])                 # as exported: no adjustment
    assert len(theirs["plant.y"]) == n
    np.testing.assert_allclose(theirs["time"], ours["time"], rtol=0, atol=1e-12)
    assert relative(theirs["plant.y"], ours["plant.y"]) <= TOL[engine]


@pytest.mark.parametrize("topology", ["dob", "rdob1"])
def test_jacobi_propagates_initial_values(fmus, topology):
    """Before the first Jacobi step every input holds its source's output at
    t = 0 (the plant's noise sample has reached the whole loop), a fixed point:
    one more pass changes nothing."""
    fmu_dir = next(iter(fmus.values())).parent
    topo, extra = resolve(topology)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], DEFAULTS["noise"],
                                  DEFAULTS["hysteresis"], DEFAULTS["seed"], extra)
    sim = CoSimulation(topo, ensure_fmus(fmu_dir), mode="jacobi", junctions=False, overrides=params)
    try:
        for inst in sim.instances.values():
            inst.initialize(0.0)
        plan = sim.plan()
        assert propagate(plan, len(sim.slots), len(sim.nodes) + 1) > 2        # a chain of feedthrough
        assert propagate(plan, len(sim.slots), len(sim.nodes) + 1) == 2       # read, and nothing changes

        def value(port):
            name, var = port.split(".", 1)
            return sim.instances[name].get(var)
        assert value("plant.y") != 0.0
        for src, dst in topo.connections:
            assert value(dst) == value(src), (src, dst)
    finally:
        sim.close()


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_plant_ignores_last_bits_of_the_step(kind, request):
    """Steps of 1e-4 s +- 1 ulp, as libcosim's clock gives them, drive the plant
    exactly like steps of 1e-4 s (components.model.validation.snapped_step), and a
    step that differs in the 12th digit does not."""
    paths = request.getfixturevalue("fmus" if kind == "pythonfmu" else "native_fmus")
    h = paper.TS
    jitter = [np.nextafter(h, 1.0), np.nextafter(h, 0.0), h]

    def outputs(steps):
        with Instance(paths["PiezoPlant"], "plant") as plant:
            plant.initialize()
            t, ys = 0.0, []
            for k, dt in enumerate(steps):
                plant.set({"u": 100.0 * np.sin(2 * np.pi * 30.0 * k * h)})
                ys.append(plant.get("y"))
                plant.step(t, dt)
                t += dt
            return np.array(ys)
    nominal = outputs([h] * 300)
    np.testing.assert_array_equal(outputs([jitter[k % 3] for k in range(300)]), nominal)
    assert not np.array_equal(outputs([h * (1 + 1e-11)] * 300), nominal)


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
