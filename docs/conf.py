"""Sphinx configuration of the fpctl documentation."""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import fpctl  # noqa: E402
from _generate import generate  # noqa: E402

project = "fpctl"
author = "the fpctl developers"
copyright = "2026, the fpctl developers"
release = fpctl.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

exclude_patterns = ["_build", "examples/README.rst", "changes"]
html_theme = "furo"
html_title = f"fpctl {release}"
html_static_path = ["_static"]
html_css_files = ["fpctl.css"]  # tables within the content column (docs/check_widths.py)

autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "within_subsection_order": "FileNameSortKey",
}

# Pages generated from the code itself (config fields, CLI reference), so they cannot drift.
generate(HERE / "_generated")
