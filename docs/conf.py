"""Sphinx settings of the docs site (``make docs``; CI builds it with warnings as errors).

Sphinx rather than MkDocs: its autodoc reads the package's Google-style docstrings (napoleon) for
the API pages with no plugin of a third party, and its ``-W`` turns every broken reference, missing
image and unknown directive into an error. The pages are Markdown (MyST), so they read on any Git
host as well. The command-line reference pages are generated from the config dataclasses by
``tools/docs/cli_reference.py``, which ``make docs`` runs before this build (the build only reads them).
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

project = "text2mesh"
author = "the text2mesh authors"
copyright = "2026, the text2mesh authors"
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build"]
myst_heading_anchors = 3  # "batch.md#the-jobs-file" links to a heading
myst_enable_extensions = ["colon_fence"]
html_theme = "furo"
html_title = "text2mesh"
html_static_path = ["_static"]
html_css_files = ["flags.css"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
nitpicky = False  # type hints name torch and numpy types that have no page here
smartquotes = False  # "--image" in prose stays two hyphens (a dash would not paste into a shell)
