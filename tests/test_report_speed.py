"""What makes `rdob report` fast gives the same numbers: a cached describing function is the
element's own, bit for bit; a section computed in the report's second process is the one
computed here; the report co-simulates with the native FMUs (its time: benchmarks/bench_report.py)."""
import dataclasses

import numpy as np
import pytest

from components.model import cglp, paper
from orchestrator.report import _helper, common, compute, frequency


def test_a_cached_describing_function_is_the_elements_own_and_read_only():
    w = 2 * np.pi * np.logspace(0, 3.5, 257)
    p = paper.CGLP_CONFIG2
    args = (p["omega_r"], p["zeta_r"], p["omega_f"], paper.CGLP_ALPHA, 0.0)
    first = frequency.cglp_df(w, *args)
    again = frequency.cglp_df(w.copy(), *args)              # equal bytes, another array: a hit
    direct = cglp.CgLp(omega_r=p["omega_r"], zeta_r=p["zeta_r"], omega_f=p["omega_f"]).describing_function(w)[0]
    assert again is first and np.array_equal(first, direct)
    with pytest.raises(ValueError):
        first[0] = 0.0
    other = frequency.cglp_df(w, *args[:-1], 0.5)             # another gamma: computed, not the hit
    assert not np.array_equal(other, first)


@pytest.mark.slow
def test_a_section_from_the_second_process_equals_the_same_section_here(tmp_path):
    (tmp_path / "there").mkdir()
    there = _helper(("describing",), tmp_path / "there", "fmus", True).result()
    here = compute(("describing",), tmp_path, "fmus", True)
    (s1, legends1), (s2, legends2) = there[0], here[0]
    assert dataclasses.asdict(s1) == dataclasses.asdict(s2) and legends1 == legends2
    assert legends2 and all(name in {f for f, _ in s2.figures} for name in legends2)


def test_the_report_runs_the_native_fmus_unless_asked_for_the_pythonfmu_ones(monkeypatch, tmp_path):
    """compute(..., native) sets what every co-simulation of the report gets (common.run, common.cosimulate)."""
    import inspect

    from orchestrator.report import build
    seen = []

    def run(name, **settings):
        seen.append(settings["native"])
        raise StopIteration
    monkeypatch.setattr("orchestrator.experiment.run", run)
    monkeypatch.setitem(common.KIND, "native", common.KIND["native"])     # restored after the test
    assert inspect.signature(build).parameters["native"].default is True
    for native in (True, False):
        with pytest.raises(StopIteration):
            compute(("experiment",), tmp_path, "fmus", native)
        with pytest.raises(StopIteration):
            common.cosimulate("dob", "fmus")
    assert seen == [True, True, False, False]    # compute leaves KIND as it set it, for the next call
