"""``rdob sweep``: the TOML spec (spec), its points run on Dask (runner), the heat maps (figures)."""
