"""A random sweep's log-uniform draws, exp(log low + u (log high - log low)), from detmath's exp and log: the same
values on every machine's libm, as close to the exact value of that formula (mpmath at 100 digits) as its rounding
in doubles allows: the logs and the argument each rounded once (4 ulps of the larger log, absolute, in the
argument, so that much relative in the value) and exp's own ulp."""
import math

import mpmath
import numpy as np

from orchestrator.sweep.spec import draws, parse


def test_log_uniform_draws_are_the_exact_formula_to_its_rounding():
    raw = {"topology": "rdob1", "random": {"n": 2000, "draw_seed": 11,
                                           "cglp.omega_r": {"low": 300.0, "high": 3000.0, "log": True},
                                           "cglp.zeta_r": {"low": 1e-3, "high": 7.5, "log": True}}}
    drawn = draws(parse(raw))
    u = np.random.default_rng(11)
    with mpmath.workdps(100):
        for name, (low, high) in (("cglp.omega_r", (300.0, 3000.0)), ("cglp.zeta_r", (1e-3, 7.5))):
            for x, value in zip(u.random(2000).tolist(), drawn[name]):
                lo, hi = mpmath.log(low), mpmath.log(high)
                exact = float(mpmath.exp(lo + mpmath.mpf(x) * (hi - lo)))
                bound = 4 * math.ulp(float(max(abs(lo), abs(hi)))) + 2.0 ** -52
                assert abs(value - exact) <= bound * exact and low <= value <= high
