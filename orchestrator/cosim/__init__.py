"""Running FMUs together: the fixed-step master (master), the Model Exchange master
    (me_master), the communication step as data (plan) and its compiled executor (executor),
    one FMU instance (fmu, info), and the run's process plumbing (interrupt, scratch)."""
