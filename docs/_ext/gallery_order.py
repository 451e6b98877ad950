"""The gallery's order: from a first model to stepping-stone planning (sphinx-gallery sort key)."""

from pathlib import Path

#: example files in reading order; files not listed follow, alphabetically
ORDER = (
    "first_limit_cycle.py",      # a built-in model: step, fixed point, multipliers
    "first_oclf.py",
    "rimless_wheel.py",          # your own model: declare, generate, check the closed form
    "compass_push_off.py",       # a user model stabilised by OCLF, continuation
    "kneed_walker.py",           # a multi-phase user model
    "walker_control.py",
    "hopper_policy.py",
    "funnels.py",
    "rrt.py",
    "surrogate.py",
    "stepping_stones.py",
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
