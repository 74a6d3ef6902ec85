"""Thin FMI 2.0 co-simulation wrappers (pythonfmu) around the numeric cores.

``SLAVES`` maps each FMU's model name to its slave class; ``rdob build``
turns every entry into ``fmus/<name>.fmu``.
"""
from __future__ import annotations

from .blocks import CgLpSlave, HinfControllerSlave, LinearFilterSlave, ReferenceSlave, SumSlave
from .plant import PiezoPlantSlave

SLAVES = {cls.model_name: cls for cls in (
    PiezoPlantSlave, HinfControllerSlave, LinearFilterSlave, CgLpSlave, SumSlave, ReferenceSlave)}
