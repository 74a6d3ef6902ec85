"""FMU of the piezo plant: P_n (eq. plantnominal) with Bouc-Wen hysteresis,
amplifier saturation and sensor noise (components.plant)."""
import inspect
import re

from .. import paper
from ..plant import PiezoPlant, nominal_tf
from .base import RdobSlave

_DEFAULTS = {name: p.default for name, p in inspect.signature(PiezoPlant).parameters.items()}

# FMI name -> (core keyword, unit, description)
PARAMETERS = {
    "u_max": ("u_max", "V", "Amplifier limit; the input saturates at +-u_max"),
    "hysteresis": ("hysteresis", None, "Bouc-Wen hysteresis on (false: linear plant P_n)"),
    "bw_alpha": ("alpha", None, "Bouc-Wen alpha (dh/du gain)"),
    "bw_beta": ("beta", "1/V", "Bouc-Wen beta"),
    "bw_gamma": ("gamma", "1/V", "Bouc-Wen gamma, |gamma| <= beta"),
    "asymmetry": ("asymmetry", None, "Loop asymmetry: alpha*(1 +- asymmetry) rising/falling"),
    "noise_std": ("noise_std", "V", "Sensor noise standard deviation (1e-4 V = 0.5 nm)"),
    "seed": ("seed", None, "Seed of the sensor noise"),
}

# P_n of eq. plantnominal, as printed: K (s^2 + z1 s + z0) / ((s^2 + a1 s + a0)(s^2 + b1 s + b0))
NOMINAL = {
    "Pn_K": (paper.P_N_GAIN, None, "P_n gain K (eq. plantnominal)"),
    "Pn_z1": (paper.P_N_ZEROS[0][1], "rad/s", "P_n zeros: s^2 + z1 s + z0"),
    "Pn_z0": (paper.P_N_ZEROS[0][2], "rad2/s2", "P_n zeros: s^2 + z1 s + z0"),
    "Pn_a1": (paper.P_N_POLES[0][1], "rad/s", "P_n first mode: s^2 + a1 s + a0"),
    "Pn_a0": (paper.P_N_POLES[0][2], "rad2/s2", "P_n first mode: s^2 + a1 s + a0"),
    "Pn_b1": (paper.P_N_POLES[1][1], "rad/s", "P_n second mode: s^2 + b1 s + b0"),
    "Pn_b0": (paper.P_N_POLES[1][2], "rad2/s2", "P_n second mode: s^2 + b1 s + b0"),
    "sensor_gain": (paper.SENSOR_GAIN, "V/um", "Capacitive sensor sensitivity"),
}

# Core keywords whose FMI parameter is named differently, for error messages.
_FMI_NAMES = {key: name for name, (key, *_) in PARAMETERS.items() if key != name}
_CORE_NAME = re.compile(r"\b(%s)\b" % "|".join(_FMI_NAMES))


class PiezoPlantSlave(RdobSlave):
    model_name = "PiezoPlant"
    model_description = ("Piezo-actuator: nominal model P_n (eq. plantnominal, amplifier V -> "
                         "sensor V, 0.2 V/um) propagated exactly per step, Bouc-Wen hysteresis "
                         "as input disturbance u_eff = u - h, +-350 V saturation, sensor noise.")
    discrete = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for name, (key, unit, text) in PARAMETERS.items():
            self.parameter(name, _DEFAULTS[key], unit, text)
        for name, (default, unit, text) in NOMINAL.items():
            self.parameter(name, float(default), unit, text)
        self.input("u", "V", "Amplifier voltage")
        self.output("y", lambda: self._outputs()[0], "V", "Sensor voltage, with noise")
        self.output("displacement", lambda: self._outputs()[1], "um", "Displacement, without noise")
        self.output("h", lambda: self._outputs()[2], "V", "Hysteresis disturbance over the coming step",
                    depends_on=("u",))
        self.core = self.make_core()

    @property
    def time(self):
        return self.core.time if self.core is not None else self.start_time

    def make_core(self):
        try:
            nominal = nominal_tf(self.Pn_K, self.Pn_z1, self.Pn_z0, self.Pn_a1, self.Pn_a0,
                                 self.Pn_b1, self.Pn_b0)
            core = PiezoPlant(nominal=nominal, sensor_gain=self.sensor_gain,
                              **{key: getattr(self, name) for name, (key, *_) in PARAMETERS.items()})
        except ValueError as exc:     # the core says 'alpha', the FMU's parameter is 'bw_alpha'
            raise ValueError(_CORE_NAME.sub(lambda m: _FMI_NAMES[m.group(1)], str(exc))) from None
        core.reset(self.start_time)
        self._cache = (None, None)
        return core

    def _outputs(self):
        key = (self.core.k, self.u)
        if self._cache[0] != key:
            self._cache = (key, self.core.outputs(self.u))
        return self._cache[1]

    def advance(self, dt):
        self.core.step(self.u, dt)
