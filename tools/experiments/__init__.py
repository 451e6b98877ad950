"""``stepmap reproduce`` targets, one module per experiment family (see tools/reproduce.py)."""
