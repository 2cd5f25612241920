# Jupyter Book 1.x configuration (the book builds with `jupyter-book build . -W`).
title: "Graph Convolutional Memory, from scratch"
author: gcmlite
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, .venv, venv, .pytest_cache, "**/.ipynb_checkpoints", .ci, tests, data, gcmlite, README.md]

execute:
  execute_notebooks: force   # notebooks are stored without outputs; the build runs them
  timeout: 1200
  allow_errors: false

parse:
  myst_enable_extensions: [dollarmath, amsmath]

sphinx:
  extra_extensions: [sphinx.ext.autodoc, sphinx.ext.napoleon]  # the API reference (book/api.md)
  config:
    html_show_copyright: false
    suppress_warnings: ["mystnb.unknown_mime_type"]
