"""Sphinx configuration of the stepmap documentation.

Build: ``pip install -e '.[docs]' && python -m sphinx -W -b html docs docs/_build``.  The gallery
runs every file of ``examples/`` (not ``examples/models/``, which holds model files), from the
examples folder, in the order of ``docs/_ext/gallery_order.py``; the animations of the chapter
pages are written at build time by ``docs/_ext/animations.py``; the API reference pages are
written by ``docs/_ext/api_pages.py`` from the front doors; the command-line page is read from
the command's parser (sphinx-argparse).
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))
os.environ.setdefault("STEPMAP_PROGRESS", "0")
os.environ.setdefault("MPLBACKEND", "Agg")

import api_pages  # noqa: E402  (docs/_ext)

project = "stepmap"
author = "stepmap contributors"
copyright = "stepmap contributors"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "matplotlib.sphinxext.plot_directive",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
    "animations",
    "comparisons",
    "api_links",
]

# "--out" stays two hyphens in the command's help (no en dashes); quotes and ellipses as usual
smartquotes_action = "qe"
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "auto_examples/*.ipynb", "auto_examples/*.py", "auto_examples/*.zip",
                    "auto_examples/*.md5", "auto_examples/*.json"]
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

# -- API reference: stepmap.optim's front door and the model builder --------------------------
api_pages.write(DOCS / "api")
autosummary_generate = True
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_validation_checks = set()

# -- the gallery ----------------------------------------------------------------------------
# examples/models/ holds the users' model files that the examples load; they share the examples'
# names but are neither executed (ignore_pattern) nor rendered, so no gallery link can break
suppress_warnings = ["sphinx_gallery.duplicate_filename"]
sphinx_gallery_conf = {
    "examples_dirs": [str(DOCS.parent / "examples")],
    "gallery_dirs": [str(DOCS / "auto_examples")],
    "filename_pattern": r".*\.py$",                   # execute every example, not only plot_*
    "ignore_pattern": r"(__init__\.py|[\\/]models[\\/].*)$",
    "within_subsection_order": "gallery_order.ExampleOrder",
    "matplotlib_animations": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "plot_gallery": "True",
    "abort_on_example_error": True,
    "parallel": True,                                 # as many example processes as sphinx's -j
}

# -- plots on the chapter pages -----------------------------------------------------------------
plot_include_source = False
plot_html_show_source_link = False
plot_html_show_formats = False
plot_formats = [("png", 100)]
plot_rcparams = {"figure.figsize": (6.4, 3.6)}

# -- HTML -----------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = "stepmap"
html_static_path = ["_static"]
html_css_files = ["stepmap.css"]
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    # the chapter pages need the width for their figures and tables
    "secondary_sidebar_items": {"chapters/*": [], "index": [],
                                **{p: ["page-toc"] for p in ("getting-started", "own-model", "architecture",
                                                             "design-notes", "cli", "api/**", "auto_examples/**")}},
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_sidebars = {"index": [], "getting-started": [], "own-model": []}
