"""What a run records and what it concludes: the row sinks (sink), the files of a run
    (output), the error metrics and spectra (results), and the status (outcome)."""
