"""Infrastructure with no numerics of its own: tables on disk and the chunked, resumable job runner
(:mod:`.store`), the executor for parallel sweeps, local processes or a Dask cluster (:mod:`.parallel`),
named blocks of flat vectors (:mod:`.layout`) and the registry of objects built once per model
(:mod:`.registry`).

The lowest layer: it imports nothing else from :mod:`stepmap.optim`.
"""
