"""What a run leaves behind: error metrics, the CSV of every signal and a
JSON record of how it was made. Files are written atomically."""
import csv
import io
import json

import numpy as np

from components.files import write_atomically
from components.paper import SENSOR_GAIN

from .outcome import SETTLE_S

SPLIT_HZ = 200.0
"""Band split of the error energy: the paper's CPSDs are read around Q's 228 Hz corner."""


def error_metrics(time, e, Ts):
    """RMS and max |e| [nm] and the error energy (integral of the PSD) below
    and above SPLIT_HZ [nm^2]; e is the sensor-volt error r - y."""
    e_nm = np.asarray(e)[np.asarray(time) >= SETTLE_S] * (1e3 / SENSOR_GAIN)
    if e_nm.size < 2:
        return {"rms_error_nm": float("nan"), "max_abs_error_nm": float("nan"),
                "error_energy_below_200hz_nm2": float("nan"), "error_energy_above_200hz_nm2": float("nan")}
    spectrum = np.abs(np.fft.rfft(e_nm)) ** 2 / e_nm.size ** 2
    spectrum[1:] *= 2.0                                   # one-sided; sums to mean(e^2)
    if e_nm.size % 2 == 0:
        spectrum[-1] /= 2.0
    f = np.fft.rfftfreq(e_nm.size, Ts)
    return {"rms_error_nm": float(np.sqrt(np.mean(e_nm ** 2))),
            "max_abs_error_nm": float(np.max(np.abs(e_nm))),
            "error_energy_below_200hz_nm2": float(spectrum[f < SPLIT_HZ].sum()),
            "error_energy_above_200hz_nm2": float(spectrum[f >= SPLIT_HZ].sum())}


def write_csv(path, columns):
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], float) for n in names])
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(names)
    writer.writerows(data.tolist())
    write_atomically(path, buffer.getvalue().encode())


def write_json(path, record):
    write_atomically(path, (json.dumps(record, indent=2, sort_keys=True, default=float) + "\n").encode())
