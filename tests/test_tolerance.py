"""fmusim's CVODE at its default tolerance (rtol 1e-4, atol = rtol * nominal) against a run at
rtol 1e-8, under an input fmusim applies exactly.

fmusim's CVODE right-hand side (Reference-FMUs fmusim/FMICVode.c, ``f``) only sets the time and
the states before asking for the derivatives; it applies a continuous input in the root function
``g`` and at the output points, so under a sine the derivatives see the input of the last
root-function call, and that stale input, not the model, sets the error (tests/test_conformance.py's
strict xfail). A piecewise-constant input changes only at input events, where fmusim sets it in
event mode and restarts CVODE: what the FMU is given is then what it integrates.
"""
import math

import numpy as np
import pytest

from components.model.cores import defaults, state_nominals
from helpers import fmusim_me, read_csv
from me_host import MeHost

# a 43 Hz square wave of 0.7 V about 0.15 V into CgLp (no other test uses it): the sign of u changes
# at every edge, so CgLp resets at every input event
FREQUENCY, AMPLITUDE, OFFSET, STOP = 43.0, 0.7, 0.15, 0.06


def square_rows():
    """(time, u) rows of the square wave: each edge twice, the left value then the right one."""
    half = 0.5 / FREQUENCY
    level = [OFFSET + AMPLITUDE, OFFSET - AMPLITUDE]
    rows, k = [(0.0, level[0])], 1
    while k * half < STOP:
        rows += [(k * half, level[(k - 1) % 2]), (k * half, level[k % 2])]
        k += 1
    return rows + [(STOP, level[(k - 1) % 2])], k - 1


def test_cglp_at_fmusim_default_tolerance_is_near_tight(native_fmus, tmp_path):
    """CgLp's y = C_r x nearly cancels x_R[0] against x_L (high-frequency gain 1600, DC gain 1); with
    the nominals of components.model.cores.state_nominals (1 / |c_i| where that is less than the
    state's size) the default-tolerance run stays within 1e-3 of max |y| of the rtol 1e-8 run
    (measured: 1.8e-4)."""
    rows, edges = square_rows()
    runs = []
    for tolerance in (None, 1e-8):
        out = tmp_path / f"{tolerance}.csv"
        proc = fmusim_me(native_fmus["CgLp"], rows, STOP, out, tolerance)
        assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
        runs.append(read_csv(out))
    loose, tight = runs
    # the same grid; an edge's time as each run's CVODE reached it (one rounding apart)
    assert len(loose) == len(tight) and np.allclose(loose["time"], tight["time"], rtol=0.0, atol=1e-12)
    # the closed form of the trigger: a reset at each edge, where u changes sign
    assert int(loose["reset_count"][-1]) == int(tight["reset_count"][-1]) == edges == math.floor(STOP * 2 * FREQUENCY)
    error = np.max(np.abs(loose["y"] - tight["y"])) / np.max(np.abs(tight["y"]))
    print(f"CgLp: max |default - rtol 1e-8| = {error:.3g} of max |y|")
    assert error <= 1e-3


@pytest.mark.slow      # CVODE at rtol 1e-8 through Python callbacks: a few seconds
def test_cglp_at_fmusims_tolerances_with_the_sine_set_in_the_rhs(native_fmus, tmp_path):
    """The sine that fmusim misses by 3.8 % (tests/test_conformance.py), now set at every
    right-hand-side evaluation as FMI 2.0 means a continuous input (tests/me_host.py, CVODE through
    fmpy's SUNDIALS): with fmusim's tolerances, rtol 1e-4 and atol = rtol * nominal, CgLp stays within
    1e-3 of max |y| of the run at rtol 1e-8 (measured 4.6e-4), and both count the closed form's resets.
    The nominals are not what fmusim's error comes from; its stale input is."""
    a, f, offset, stop = 0.8, 37.0, 0.1, 0.06
    nominals = np.array(state_nominals("CgLp", defaults("CgLp")))
    grid = np.arange(0.0, stop + 1e-9, 1e-4)
    runs = []
    for rtol in (1e-4, 1e-8):
        host = MeHost(native_fmus["CgLp"], tmp_path / f"{rtol}", solver="cvode",
                      inputs=lambda t: {"u": offset + a * math.sin(2 * math.pi * f * t)})
        runs.append(host.run(stop, grid, ["y", "reset_count"], rtol=rtol, atol=rtol * nominals))
    loose, tight = runs
    w = 2 * math.pi * f     # resets where 0.8 sin(w t) = -0.1, two a period
    first, second = (math.pi + math.asin(offset / a)) / w, (2 * math.pi - math.asin(offset / a)) / w
    expected = sum(1 for k in range(3) for t in (first + k * 2 * math.pi / w, second + k * 2 * math.pi / w)
                   if t <= stop)
    assert loose["reset_count"][-1] == tight["reset_count"][-1] == expected
    error = np.max(np.abs(loose["y"] - tight["y"])) / np.max(np.abs(tight["y"]))
    print(f"CgLp, sine in the right-hand side: max |rtol 1e-4 - rtol 1e-8| = {error:.3g} of max |y|")
    assert error <= 1e-3
