"""The report's co-simulations run on the native FMUs: every loop the report runs, the DOB fed
the clipped amplifier output among them, gives the pythonfmu FMUs' bits."""
import numpy as np
import pytest

from orchestrator.experiment import run


@pytest.mark.parametrize("loop", ["dob", "rdob1-gamma0.9"])
def test_a_dob_fed_the_clipped_amplifier_output_runs_natively_with_the_pythonfmu_bits(loop, fmus, native_fmus):
    """The native FMUs declare their outputs' dependencies on the states too (they have Model
    Exchange); plant.y does not depend on plant.u, so there is no algebraic loop."""
    kw = {"dob_input": "clipped", "stop_time": 0.2}
    native = run(loop, native=True, fmus=native_fmus, **kw)
    python = run(loop, fmus=fmus, **kw)
    assert native.status["status"] == python.status["status"] == "ok"
    assert native.status["fmu_kind"] == "native"
    for column, values in python.signals.items():
        assert np.array_equal(native.signals[column], values), column
