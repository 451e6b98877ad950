"""``stepmap reproduce`` targets, one module per experiment family (see tools/reproduce.py), and
the published data they compare with (:mod:`.peer_solutions`: the hopper's SNOPT OCLF solutions)."""
