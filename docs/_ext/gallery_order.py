"""The gallery's order: from a first model through the thesis's chapters to a user's own model
and planning for any model (sphinx-gallery's ``within_subsection_order``)."""

from pathlib import Path

#: example files in reading order; a file not listed follows them, alphabetically
ORDER = (
    "first_limit_cycle.py",      # a built-in model: one step, a fixed point, its multipliers
    "first_oclf.py",             # one OCLF solve, checked on the exact map, in closed loop
    "walker_control.py",         # ch. 2: the simplest walker's foot placement against pole placement
    "kuo_walker_control.py",     # ch. 3: the Kuo walker's foot placement against push-off
    "hopper_policy.py",          # ch. 4: tabulate the OCLF, fit policies, verify them
    "funnels.py",                # ch. 5: a cycle library, ROAs and a funnel transition
    "rrt.py",                    # ch. 6: a policy over fixed points and an RRT over ROAs
    "surrogate.py",              # ch. 7: the step dataset, the polynomial surrogate, the classifier
    "stepping_stones.py",        # ch. 7: MPC across stepping stones, surrogate against exact map
    "rimless_wheel.py",          # your own model: declare, load, check against the closed forms
    "compass_push_off.py",       # your own model stabilised by OCLF
    "kneed_walker.py",           # your own model with two phases of different dimension
    # planning for a model that is not a hopper (the Kuo walker), on the generic layers
    "walker_stepping_stones.py", # stepping stones: the real-time planner on its exact map and a surrogate
    "walker_policy.py",          # a tabulated OCLF policy and fitted policies, verified as in ch. 4
    "walker_funnels.py",         # funnels and an RRT between two of its walking speeds
)


class ExampleOrder:
    """sphinx-gallery ``within_subsection_order``: the position in :data:`ORDER`, then the name."""

    def __init__(self, src_dir):
        self.src_dir = src_dir

    def __call__(self, filename: str):
        name = Path(filename).name
        return (ORDER.index(name) if name in ORDER else len(ORDER), name)

    def __repr__(self):
        return f"<{self.__class__.__name__}>"
