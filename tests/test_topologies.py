"""The co-simulated topologies against independent references."""
import numpy as np
import pytest
import scipy.signal as sg

from monolithic import simulate
from orchestrator import run
from orchestrator.cosim.master import AlgebraicLoop, CoSimulation
from orchestrator.cosim import core_loop
from orchestrator.defaults import DEFAULTS
from orchestrator.experiment import experiment_overrides, resolve
from orchestrator.topologies import MAIN_JOB, Block, Topology, choices


def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


def rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def derived_reference(name, n, seed=3):
    """The loop evaluated on the numeric cores (orchestrator.cosim.core_loop), from the same description."""
    topo, overrides = resolve(name)
    params = experiment_overrides(topo, DEFAULTS["ref_freq"], DEFAULTS["ref_amp"], DEFAULTS["noise"],
                                  DEFAULTS["hysteresis"], seed, overrides)
    return topo, core_loop.simulate(topo, n, params)


@pytest.mark.parametrize("topology", choices())
def test_cosimulation_equals_the_loop_derived_from_the_topology(fmus, topology):
    """Hysteresis and noise on, seed 3; the RDOBs both as published and with partial reset."""
    res = run(topology, stop_time=0.05, fmu_dir=fmu_dir(fmus), seed=3)
    topo, ref = derived_reference(topology, len(res.signals["time"]))
    for column, port in topo.signals.items():
        if port:
            port = {dst: src for src, dst in topo.connections}.get(port, port)
            assert rel(res.signals[column], ref[port]) < 1e-9, column
    if topology != "openloop":
        d_hat = res.signals["u"] - res.signals["u_p"]
        assert np.allclose(res.signals["d_hat"], d_hat, rtol=0, atol=1e-12 * np.max(np.abs(res.signals["u"])))
        assert (topology == "hinf") == (not np.any(res.signals["d_hat"]))


@pytest.mark.parametrize("topology", MAIN_JOB)
def test_hand_written_witnesses_agree_with_the_derived_loop(topology):
    """Fixed witnesses: one loop per set-up of the paper written out by hand (tests/monolithic.py); a
    topology added to the registry is checked against its derived loop above, and needs no witness."""
    topo, ref = derived_reference(topology, 2000)
    overrides = resolve(topology)[1] or {}
    y, u_p = simulate(topo.name, 2000, plant={"seed": 3}, cglp=overrides.get("cglp", {}))
    assert rel(ref["plant.y"], y) < 1e-9
    assert rel(ref[{dst: src for src, dst in topo.connections}["plant.u"]], u_p) < 1e-9


def closed_loop_reference(n, amplitude=0.2, frequency=30.0):
    """y = P_nd C / (1 + P_nd C) r from the paper's printed coefficients (scipy only)."""
    num = 5.8e4 * np.array([1, 439.8, 1.934e7])
    den = np.polymul([1, 754, 1.421e7], [1, 638.3, 3.948e7])
    P = sg.cont2discrete((num, den), 1e-4, "zoh")
    P = sg.TransferFunction(np.trim_zeros(np.squeeze(P[0]), "f"), P[1], dt=1e-4)
    cz = 777.9 * np.poly([0.9725, -0.06267, *np.roots([1, -1.844, 0.9391]), *np.roots([1, -1.523, 0.8819])])
    cp = np.poly([-0.904, 0.9979, 0.9982, -0.02331, *np.roots([1, -1.555, 0.789])])
    loop_n, loop_d = np.polymul(P.num, cz.real), np.polymul(P.den, cp.real)
    T = sg.dlti(loop_n, np.polyadd(loop_d, loop_n), dt=1e-4)
    r = amplitude * np.sin(2 * np.pi * frequency * np.arange(n) * 1e-4)
    return np.squeeze(sg.dlsim(T, r)[1])


@pytest.mark.parametrize("topology", ["hinf", "dob", "rdob1"])
def test_nominal_plant_gives_the_outer_complementary_sensitivity(fmus, topology):
    """Hysteresis off, noise 0, P = P_n: the DOB estimates d_hat = 0, so y = T_c r."""
    res = run(topology, stop_time=0.3, noise=0.0, hysteresis=False, fmu_dir=fmu_dir(fmus))
    assert res.status["status"] == "ok"
    assert rel(res.signals["y"], closed_loop_reference(len(res.signals["y"]))) < 1e-8


def test_algebraic_loop_is_refused_with_the_cycle(fmus):
    topo = Topology("loop", "C in a loop with itself", {"controller": Block("HinfController"),
                    "sum": Block("Sum")}, (("controller.y", "sum.u1"), ("sum.y", "controller.u")), {})
    with pytest.raises(AlgebraicLoop, match="controller -> sum -> controller|sum -> controller -> sum"):
        CoSimulation(topo, fmus)


def test_jacobi_delays_each_feedthrough_link_by_one_step(fmus):
    """Jacobi on hinf, against a hand-written recursion of the cores: every
    output at k is computed from the inputs set at k-1 (the sum junction's
    too), then all inputs are set and all blocks step."""
    from components.model import paper
    from components.model.lti import DiscreteTF, z_inverse
    from components.model.plant import PiezoPlant
    from components.model.sources import Reference
    res = run("hinf", stop_time=0.02, master="jacobi", noise=0.0, hysteresis=False, fmu_dir=fmu_dir(fmus))
    ref, plant = Reference(), PiezoPlant(noise_std=0.0, hysteresis=False)
    C = DiscreteTF(*z_inverse(*paper.hinf_controller()))
    e_in, c_in, p_in = (0.0, 0.0), 0.0, 0.0      # inputs of the junction, C, plant set last step
    ys = []
    for k in range(len(res.signals["time"])):
        r, y = ref.output(k * 1e-4), plant.outputs(p_in)[0]
        e = e_in[0] - e_in[1]       # the junction sees last step's inputs
        u = C.output(c_in)
        ys.append(y)
        e_in, c_in, p_in = (r, y), e, u
        C.update(c_in)
        plant.step(p_in, 1e-4)
    assert rel(res.signals["y"], np.array(ys)) < 1e-12


@pytest.mark.parametrize("topology", ["dob", "rdob1-gamma0.9", "rdob2-gamma0.9-wf1250"])
def test_sum_fmus_give_the_same_loop_as_junctions(fmus, topology):
    """Every topology is also pure FMU connections (for export): with the Sum
    FMU in place of the master's junctions the Gauss-Seidel run is identical."""
    a = run(topology, stop_time=0.05, fmu_dir=fmu_dir(fmus))
    b = run(topology, stop_time=0.05, fmu_dir=fmu_dir(fmus), junctions=False)
    assert set(b.status["instances"]) == set(a.status["instances"])
    assert b.status["instances"]["up"].get("computed_as") is None
    for column in ("y", "u_p", "d_hat", "e"):
        assert np.array_equal(a.signals[column], b.signals[column])


def test_a_variants_settings_survive_an_override_of_another_parameter():
    """--set cglp.reset_band=... on rdob1-gamma0.9 keeps gamma 0.9 (merged per parameter, not per instance)."""
    _, overrides = resolve("rdob2-gamma0.9-wf1250", {"cglp": {"reset_band": 1e-4}, "plant": {"gain_error": 0.2}})
    assert overrides["cglp"] == {"gamma": 0.9, "omega_f": 2 * np.pi * 1250.0, "reset_band": 1e-4}
    assert overrides["plant"] == {"gain_error": 0.2}
    assert resolve("rdob1-gamma0.9", {"cglp": {"gamma": 0.5}})[1] == {"cglp": {"gamma": 0.5}}
