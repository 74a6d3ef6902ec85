"""Loads the rdob-cosim FMUs with fmpy, wires the paper's topologies and
steps them at 10 kHz."""
