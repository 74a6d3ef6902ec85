"""FMUs of the discrete blocks: transfer functions (Q, Q1, Q2, Q*P_n^-1, C),
the CgLp reset element, the signed sum and the reference source."""
import math

from ..model.cores import CGLP_PARAMETERS, DEFAULT_TF, cglp_defaults, make_cglp, make_filters
from ..model.lti import MAX_ORDER, padded
from ..model.sources import Reference, Sum
from .base import RdobSlave


class TransferFunctionSlave(RdobSlave):
    """y = F(z) u  (+ F_b(z) u_b when ``second_input``), F = b(z^-1)/a(z^-1).

    The u_b path must be strictly proper (b_b[0] = 0): it exists to close the
    DOB loop d_hat = Q P_n^-1 y - Q u_p, where a direct feedthrough from
    u_p would be an algebraic loop.
    """

    defaults = None          # (b, a) in lfilter convention
    second_input = False
    any_step = True
    unit = "V"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        b, a = self.defaults
        self.coefficients = {"b": padded(b), "a": padded(a)}
        paths = [("b", "a", "u")]
        if self.second_input:
            self.coefficients.update(b_b=padded([0.0]), a_b=padded([1.0]))
            paths.append(("b_b", "a_b", "u_b"))
        for bname, aname, uname in paths:
            for cname in (bname, aname):
                for i in range(MAX_ORDER + 1):
                    self.parameter(f"{cname}[{i}]", self.coefficients[cname][i], None,
                                   f"{'numerator' if cname.startswith('b') else 'denominator'} "
                                   f"coefficient of z^-{i} on the {uname} path",
                                   store=self._coefficient_access(cname, i))
        self.input("u", self.unit, "Filter input")
        if self.second_input:
            self.input("u_b", self.unit, "Second input, strictly proper path F_b(z)")
        # y(k) never depends on u_b(k): that path is strictly proper by construction
        self.output("y", self._y, self.unit, "Filter output", depends_on=("u",))
        self.core = self.make_core()

    def _coefficient_access(self, cname, i):
        values = self.coefficients[cname]

        def setter(v):
            values[i] = float(v)
        return (lambda: values[i]), setter

    def make_core(self):
        return make_filters(self.coefficients, self.instance_name, self.second_input)

    def _y(self):
        y = self.core[0].output(self.u)
        if self.second_input:
            y += self.core[1].output(self.u_b)
        return y

    def advance(self, n):
        for _ in range(n):
            self.core[0].update(self.u)
            if self.second_input:
                self.core[1].update(self.u_b)
        self.k += n

    def snapshot(self):
        return self.k, [list(f.state) for f in self.core]

    def restore(self, saved):
        self.k, states = saved
        for f, state in zip(self.core, states):
            f.state[:] = state

    def nonfinite_state(self):
        for f, path in zip(self.core, ("u", "u_b")):
            for i, x in enumerate(f.state):
                if not math.isfinite(x):
                    return f"the state x[{i}] of the {path} path (= {x})"
        return None


class LinearFilterSlave(TransferFunctionSlave):
    model_name = "LinearFilter"
    model_description = ("Discrete transfer function y = F(z) u + F_b(z) u_b; default F = Q of "
                         "eq. Q-filter, F_b = 0. Serves Q, Q1 (eq. Qfilter), Q2 = Q/Q1 and the "
                         "DOB estimate d_hat = Q P_nd^-1 y - Q u_p.")
    defaults = DEFAULT_TF["LinearFilter"]
    second_input = True


class HinfControllerSlave(TransferFunctionSlave):
    model_name = "HinfController"
    model_description = ("The paper's discrete H-infinity controller C(z), eq. eq_controller1 "
                         "(gain 777.9, six zeros, six poles, 10 kHz); biproper.")
    defaults = DEFAULT_TF["HinfController"]


class CgLpSlave(RdobSlave):
    model_name = "CgLp"
    model_description = ("Constant-gain Lead-phase reset element (section 3.4): SORE R "
                         "(eq. Reset-lag) in series with the lead L (eq. Linear-lead); defaults "
                         "are the paper's config-1 design with zero-crossing resets. Other "
                         "triggers: reset band, dwell time, fixed instants, external signal "
                         "u_reset; method 1 is the sampled (trapezoid) implementation.")
    any_step = True

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = cglp_defaults()
        for name, (_, unit, text) in CGLP_PARAMETERS.items():
            self.parameter(name, defaults[name], unit, text)
        self.input("u", "V", "Reset element input; the trigger watches it unless external_reset")
        self.input("u_reset", "V", "Reset trigger signal, watched instead of u when external_reset")
        inputs = ("u", "u_reset")
        self.output("y", lambda: self.core.output(self.u, self.u_reset), "V", "Element output",
                    depends_on=inputs)
        self.output("reset_count", lambda: self.core.pending_resets(self.u, self.u_reset), None,
                    "Number of resets so far", depends_on=inputs, kind=int)
        self.core = self.make_core()

    def make_core(self):
        return make_cglp({name: getattr(self, name) for name in CGLP_PARAMETERS}, self.Ts)

    def advance(self, n):
        for _ in range(n):
            count = self.core.reset_count
            self.core.update(self.u, self.u_reset)
            for number in range(count + 1, self.core.reset_count + 1):
                self.log(f"{self.instance_name}: reset #{number} at "
                         f"t = {self.sample_time:.6f} s (input {self.u:.4g})", category="logEvents")
            self.k += 1

    def snapshot(self):
        return self.k, self.core.snapshot()

    def restore(self, saved):
        self.k, core = saved
        self.core.restore(core)

    def nonfinite_state(self):
        for name, values in (("SORE state x", self.core.x), ("lead state", self.core.lead.state)):
            for i, x in enumerate(values):
                if not math.isfinite(x):
                    return f"the {name}[{i}] (= {x})"
        return None


class SumSlave(RdobSlave):
    model_name = "Sum"
    model_description = "Signed summing junction y = sum_i sign_i * u_i, up to 4 inputs."

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i, s in enumerate(Sum.DEFAULT_SIGNS, start=1):
            self.parameter(f"sign{i}", s, None, f"Weight of input u{i} (+1, -1 or 0)")
        for i in range(1, 5):
            self.input(f"u{i}", "V", f"Summand {i}")
        self.output("y", lambda: self.core.output(self.u1, self.u2, self.u3, self.u4), "V",
                    "Weighted sum", depends_on=("u1", "u2", "u3", "u4"))
        self.core = self.make_core()

    def make_core(self):
        return Sum((self.sign1, self.sign2, self.sign3, self.sign4))

    def advance(self, n):
        self.k += n


class ReferenceSlave(RdobSlave):
    model_name = "Reference"
    model_description = ("Reference source r(k) = offset + amplitude*sin(2 pi f k Ts + phase) "
                         "+ step_height*[k Ts >= step_time]; default the paper's 30 Hz sine.")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, default, unit, text in Reference.PARAMETERS:
            self.parameter(name, default, unit, text)
        self.output("y", lambda: self.core.output(self.sample_time), "V", "Reference signal")
        self.core = self.make_core()

    def make_core(self):
        return Reference(**{name: getattr(self, name) for name, *_ in Reference.PARAMETERS})

    def advance(self, n):
        self.k += n
