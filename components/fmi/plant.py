"""FMU of the piezo plant: P_n (eq. plantnominal) with Bouc-Wen hysteresis,
amplifier saturation and sensor noise, optionally the amplifier's bandwidth and
slew limit and a mismatched plant (components.model.plant). Its variables are the
PiezoPlant table of components.model.cores."""
from __future__ import annotations

from .base import RdobSlave


class PiezoPlantSlave(RdobSlave):
    model_name = "PiezoPlant"
    model_description = ("Piezo-actuator: nominal model P_n (eq. plantnominal, amplifier V -> "
                         "sensor V, 0.2 V/um) propagated exactly per step, Bouc-Wen hysteresis "
                         "as input disturbance u_eff = u - h, +-350 V saturation, sensor noise; "
                         "optional amplifier bandwidth and slew limit, gain error and extra mode.")
