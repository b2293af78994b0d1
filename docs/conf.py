"""Sphinx configuration of the vpf_gym documentation (furo theme, MyST Markdown).

The source folder is the repository
(``python -m sphinx -E -W --keep-going -q -c docs . build/docs``), so that the pages
here, the committed results in ``benchmarks/results`` and the CHANGELOG link to each
other as documents; ``include_patterns`` picks what is part of the site.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "_ext"))

import vpf_gym

project = "vpf_gym"
author = "vpf_gym contributors"
release = vpf_gym.__version__
version = release

root_doc = "docs/index"
include_patterns = [
    "docs/*.md",
    "docs/envs/*.md",
    "docs/_api/*.rst",
    "benchmarks/results/*.md",
    "CHANGELOG.md",
]
exclude_patterns = ["build", "docs/_build"]

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinxarg.ext",
    "vpf_env_pages",
    "vpf_docstrings",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

autosummary_generate = True
autosummary_imported_members = False
# a package's re-exports (its __all__) are documented where they are defined, once
autodoc_default_options = {"members": True, "show-inheritance": True, "ignore-module-all": True}
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # Gymnasium's own reset/step docs are Gymnasium's
autodoc_typehints = "description"
templates_path = ["_templates", "docs/_templates"]  # confdir (html), srcdir (autosummary)

html_theme = "furo"
html_title = f"vpf_gym {release}"
html_static_path = ["_static"]
html_extra_path = ["_root"]  # index.html at the site's top: forwards to docs/
