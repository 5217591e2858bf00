"""Design studies at scale: grids of scene runs on Dask, one resumable Parquet table, figures.

``grid`` owns the grids (the thesis grid of scenes.md and validated TOML files),
``runner`` runs them in batches on a dask.distributed cluster and writes the table,
``figures`` draws the (k_m, R_c) maps and the generated design summary, ``bench``
times the full grid and measures the accuracy of the sweep's mesh and step.
"""
