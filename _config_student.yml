# Jupyter Book 1 configuration, student edition.
# Never run the Jupyter Book 2 CLI here: it rewrites this file into myst.yml and cannot build offline.
#
# STUDENT EDITION (`make student`): a copy of _config.yml with solutions hidden and no chapter
# source in the output. Keep it identical to _config.yml except `title`,
# `sphinx.config.hide_solutions` and the STUDENT-ONLY settings marked below
# (tests/test_book_config.py checks it).

title: "ROSER: why RL components help or hurt each other (student edition)"
author: The ROSER course-book authors
logo: ""

# The book root is the repo root: Sphinx would otherwise read hidden folders, the venv and the
# converted notebooks as pages, despite only_build_toc_files.
only_build_toc_files: true
exclude_patterns:
  - .venv
  - .git
  - .github
  - .ci
  - .pytest_cache
  - _build
  - _build/nbval
  - tests
  - data
  - roser_lib
  - bench
  - scripts
  - runs
  - "*.egg-info"
  - "**.ipynb_checkpoints"
  - README.md

execute:
  # cache: re-executes a chapter only when its code cells change. The cache does NOT notice changes
  # in roser_lib or in installed packages: `make book`, `make test` and CI clear it and use --all.
  execute_notebooks: cache
  # Seconds per cell (the default is 30). A cell that takes longer fails the build; book-mode
  # training cells take minutes on a loaded 2-core machine, so the limit is generous.
  timeout: 1800
  run_in_temp: false
  allow_errors: false
  stderr_output: show

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath
    - colon_fence
    - deflist
    - html_image

bibtex_bibfiles:
  - book/references.bib
bibtex_reference_style: label

html:
  use_edit_page_button: false
  use_repository_button: false
  use_issues_button: false
  use_multitoc_numbering: true
  home_page_in_navbar: true
  baseurl: ""
  comments:
    hypothesis: false
    utterances: false

# No launch buttons: nothing in the built book needs the network.
launch_buttons:
  notebook_interface: jupyterlab
  binderhub_url: ""
  jupyterhub_url: ""
  colab_url: ""
  deepnote_url: ""
  thebe: false

# repository.url is left out on purpose: the theme aborts on URLs that are not GitHub-style.

sphinx:
  # Merge the settings below into Jupyter Book's own (theme options included) instead of
  # replacing whole dicts: the student edition adds one theme option and keeps the rest.
  recursive_update: true
  # book/_ext/roser_book.py: one copy of each page script (sphinx-thebe adds its own twice), and
  # docstrings' |x| (absolute values) are not RST substitutions on the API page.
  local_extensions:
    roser_book: book/_ext
  extra_extensions:
    - sphinx_exercise
    # API reference (book/api.md): roser_lib is installed editable, so autodoc imports it.
    - sphinx.ext.autodoc
    - sphinx.ext.autosummary
    # MathJax from a local copy (copied into _static/mathjax/): the book reads offline.
    - sphinx-mathjax-offline
  config:
    # sphinx-exercise: solutions are hidden in the student edition.
    hide_solutions: true
    bibtex_default_style: plain
    html_show_copyright: false
    nb_execution_show_tb: true
    # Offline: MathJax is served from _static/mathjax (sphinx-mathjax-offline), and MyST-NB's
    # ipywidgets loader (require.js + the widget manager from two CDNs) is off, so no page loads
    # anything from the network. Widgets show their static figure beside them in the book
    # (book spec); they are live only when a chapter is opened as a notebook.
    mathjax_path: mathjax/tex-chtml.js
    nb_ipywidgets_js: {}
    # pydata-sphinx-theme's light/dark switch: without a default a first visit logs
    # "Got invalid theme mode" as a console error.
    html_context:
      default_mode: auto
    # STUDENT-ONLY settings (tests/test_book_config.py allows exactly these to differ): no page
    # source is copied into the output (_sources/), linked, or offered by the theme's download
    # button (.md / .ipynb of a chapter carry its solutions).
    html_copy_source: false
    html_show_sourcelink: false
    html_theme_options:
      use_download_button: false
    # API page: type hints in the descriptions; members in source order.
    autodoc_typehints: description
    autodoc_member_order: bysource
    autosummary_generate: false
    autodoc_inherit_docstrings: false  # gymnasium's own docstrings are not this book's
    # Cross-references inside docstrings (types from torch/pandas/gymnasium, private names) resolve
    # where they can; -n must not fail the book on the rest. Chapter references stay nitpicky.
    nitpick_ignore_regex:
      - ["py:.*", "(?s).*"]  # (?s): a role split over two docstring lines has a newline in its target
