"""FMU of the piezo plant: P_n (eq. plantnominal) with Bouc-Wen hysteresis,
amplifier saturation and sensor noise, optionally the amplifier's bandwidth and
slew limit and a mismatched plant (components.model.plant)."""
from ..model.cores import PLANT_NOMINAL, PLANT_PARAMETERS, make_plant, plant_defaults
from .base import RdobSlave

# FMI name -> (core keyword, unit, description) and the printed P_n: components.model.cores
PARAMETERS, NOMINAL = PLANT_PARAMETERS, PLANT_NOMINAL


class PiezoPlantSlave(RdobSlave):
    model_name = "PiezoPlant"
    model_description = ("Piezo-actuator: nominal model P_n (eq. plantnominal, amplifier V -> "
                         "sensor V, 0.2 V/um) propagated exactly per step, Bouc-Wen hysteresis "
                         "as input disturbance u_eff = u - h, +-350 V saturation, sensor noise; "
                         "optional amplifier bandwidth and slew limit, gain error and extra mode.")
    discrete = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        defaults = plant_defaults()
        for name, (key, unit, text) in PARAMETERS.items():
            self.parameter(name, defaults[name], unit, text)
        for name, (default, unit, text) in NOMINAL.items():
            self.parameter(name, float(default), unit, text)
        self.input("u", "V", "Amplifier voltage")
        self.output("y", lambda: self._outputs()[0], "V", "Sensor voltage, with noise")
        self.output("displacement", lambda: self._outputs()[1], "um", "Displacement, without noise")
        self.output("h", lambda: self._outputs()[2], "V", "Hysteresis disturbance over the coming step",
                    depends_on=("u",))
        self.output("u_amp", lambda: self.core.amplifier(self.u), "V",
                    "Amplifier output voltage at t_k: clipped, slew-limited, after its pole (what a DOB "
                    "measures)", depends_on=("u",))
        self.core = self.make_core()

    @property
    def time(self):
        return self.core.time if self.core is not None else self.start_time

    def make_core(self):
        core = make_plant({name: getattr(self, name) for name in plant_defaults()})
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
