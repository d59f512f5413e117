"""Sphinx configuration of the sb3-tedqn documentation (`make docs`)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))

import sb3_tedqn

project = "sb3-tedqn"
author = "the sb3-tedqn authors"
copyright = f"2026, {author}"  # the footer, as in LICENSE
release = version = sb3_tedqn.__version__
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "sphinx.ext.viewcode"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
# docs/results/<grid>/ holds the per-run files and re-rendered reports of each grid: data, not pages
exclude_patterns = ["_build", "results/**"]
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
html_theme = "sphinx_rtd_theme"
html_title = f"sb3-tedqn {release}"
autodoc_member_order = "bysource"
autodoc_default_options = {"show-inheritance": True}
autodoc_typehints = "description"
autodoc_mock_imports: list[str] = []
suppress_warnings = ["myst.xref_missing"] if os.environ.get("SB3_TEDQN_DOCS_LENIENT") else []
html_static_path = ["_static"]
html_css_files = ["tables.css"]  # wide tables wrap their cells instead of scrolling sideways
