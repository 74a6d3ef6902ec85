"""The numeric cores: one module per paper block (P_n, C, Q, Q1, Q2, SORE, CgLp), numpy and
    the standard library only, no FMI. ``cores.make`` builds the object an FMU wraps."""
