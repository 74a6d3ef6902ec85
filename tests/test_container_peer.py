"""A peer side by side: fmpy's container FMU (fmpy.container_fmu) of the native component FMUs, wired as
`rdob export-ssp` wires them (one inner FMU an instance, every junction a Sum FMU), against our masters.

fmpy's container (0.3.32) steps its components one after the other in a fixed order, then passes its
connections once, in the order it was given them, each a get from the source and a set of the destination
at once; it makes the same one pass in Initialization Mode. So what a Sum FMU's output carries depends on
the order of the connections, and the SSP's order (the topology's) is neither master:
- connections sorted *against* the direct-feedthrough order (a junction's output read before its inputs
  are set): every link lags one step, our Jacobi master exactly, except that its first step starts from one
  exchange of the initial values, where our Jacobi master (as libcosim and ecos) first propagates them to
  a fixed point;
- connections sorted *along* it: every junction sees its inputs of the same instant, `rdob run --native`
  (Gauss-Seidel) exactly;
- the topology's order: some links lag and others do not; y differs from both from the second sample on.
"""
import fmpy
import numpy as np
import pytest

import orchestrator.cosim.master
from orchestrator.experiment import Experiment, run

from fmpy_container import causal_order, container_fmu

# the quick tier leaves these out: the container and loop FMUs are built and run for each case
pytestmark = pytest.mark.slow

STOP = 0.1                      # [s], 1000 steps at Ts
TS = 1e-4


def experiment(topology, fmu_dir, **settings):
    return Experiment.of(topology, native=True, stop_time=STOP, fmu_dir=fmu_dir, **settings)


def container_y(exp, order, folder):
    fmu = container_fmu(exp, folder / "container.fmu", folder / "build", order)
    result = fmpy.simulate_fmu(str(fmu), stop_time=STOP, step_size=TS, output_interval=TS, output=["plant.y"])
    assert np.array_equal(result["time"], np.arange(len(result)) * TS)
    return result["plant.y"]


@pytest.fixture(params=["dob", "rdob1"])
def jacobi(request, native_fmu_dir):
    """(the experiment of `rdob run --native --master jacobi` with Sum FMUs, its y)."""
    exp = experiment(request.param, native_fmu_dir, master="jacobi", junctions=False)
    return exp, run(exp).signals["y"]


def test_against_feedthrough_order_is_jacobi_from_one_exchange(jacobi, tmp_path, monkeypatch):
    exp, y_jacobi = jacobi
    y = container_y(exp, causal_order(exp)[::-1], tmp_path)
    assert not np.array_equal(y, y_jacobi)                    # the initial values: one exchange, no fixed point
    # our Jacobi master without its initial-value propagation: its first step's exchange is the only one
    monkeypatch.setattr(orchestrator.cosim.master, "propagate", lambda plan, width, rounds: 0)
    np.testing.assert_array_equal(y, run(exp).signals["y"])


def test_along_feedthrough_order_is_gauss_seidel(jacobi, tmp_path, native_fmu_dir):
    exp, y_jacobi = jacobi
    y = container_y(exp, causal_order(exp), tmp_path)
    gauss_seidel = run(experiment(exp.topology, native_fmu_dir)).signals["y"]      # rdob run --native
    np.testing.assert_array_equal(y, gauss_seidel)
    assert not np.array_equal(y, y_jacobi)


def test_ssp_order_is_neither(jacobi, tmp_path, native_fmu_dir):
    exp, y_jacobi = jacobi
    y = container_y(exp, None, tmp_path)                      # the topology's connections, as the SSP lists them
    gauss_seidel = run(experiment(exp.topology, native_fmu_dir)).signals["y"]
    for other in (y_jacobi, gauss_seidel):
        assert y[0] == other[0] and y[1] != other[1]          # the plant's first sample, then apart
