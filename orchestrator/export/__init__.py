"""For other FMI tools: SSP archives (ssp) and their runs in libcosim and ecos (engines),
    FMI Cross-Check files (crosscheck), and the environment a non-Python host needs (hostenv)."""
