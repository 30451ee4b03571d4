"""Sphinx configuration: the Markdown pages (MyST), the README as the introduction and the demos as
pages made from their own source (``_ext/demo_pages.py``).  ``make docs`` builds it with warnings as
errors into ``docs/_build/html``."""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

project = "fem_poroib"
author = "the fem_poroib authors"
copyright = "2015 (the method: Strychalski, Copos, Lewis & Guy), the fem_poroib authors"
extensions = ["myst_parser", "demo_pages"]
source_suffix = {".md": "markdown"}
master_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "README.md"]
myst_heading_anchors = 4  # the pages link to each other's sections by their GitHub-style slugs
myst_enable_extensions = ["dollarmath"]
html_theme = "alabaster"
html_static_path = []
html_title = "fem_poroib"
pygments_style = "sphinx"
