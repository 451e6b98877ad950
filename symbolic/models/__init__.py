"""The thesis's models, one module each; see each module's docstring for its equations.

``MODELS`` maps a model name to its ``build(**options)``; ``VARIANTS`` maps each generated
module name to (model name, options).  ``stepmap codegen`` prints every variant.
"""

from . import compass_gait, hopper, hopper_nondim, kuo_walker, simplest_walker

MODELS = {
    "compass_gait": compass_gait.build,
    "simplest_walker": simplest_walker.build,
    "kuo_walker": kuo_walker.build,
    "hopper": hopper.build,
    "hopper_nondim": hopper_nondim.build,
}

VARIANTS = {
    "compass_gait": ("compass_gait", {}),
    "simplest_walker": ("simplest_walker", {}),
    "simplest_walker_scuffing": ("simplest_walker", {"scuffing": True}),
    "kuo_walker": ("kuo_walker", {}),
    "hopper": ("hopper", {}),
    "hopper_switch_ldot": ("hopper", {"switch": "ldot"}),
    "hopper_nondim": ("hopper_nondim", {}),
    "hopper_nondim_switch_ldot": ("hopper_nondim", {"switch": "ldot"}),
}
