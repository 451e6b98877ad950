"""Infrastructure with no numerics of its own: tables on disk and the chunked, resumable job runner
(:mod:`.store`), and the executor for parallel sweeps, local processes or a Dask cluster (:mod:`.parallel`).

The lowest layer: it imports nothing else from :mod:`stepmap.optim`.
"""
