"""Builders: the pythonfmu FMUs (pythonfmu_build), the self-contained C FMUs (native_build),
    the check that tells a sound FMU of ours from a damaged or foreign one (fmu_check), and
    the atomic, reproducible file writers (files). No FMU runs this package."""
