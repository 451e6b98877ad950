"""The ``stepmap`` command and what it runs: :mod:`~stepmap.tools.cli` (the subcommands, thin
wrappers over library functions), :mod:`~stepmap.tools.arguments` (their argument values),
:mod:`~stepmap.tools.reproduce` and :mod:`~stepmap.tools.experiments` (the thesis reports),
:mod:`~stepmap.tools.bench` (benchmarks) and :mod:`~stepmap.tools.animate` (animations).
No numerics of their own (``tests/test_layers.py``)."""
