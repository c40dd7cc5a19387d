title: "hompc: hierarchical MPC for heterogeneous fleets"
author: hompc developers
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns: [_build, "**.ipynb_checkpoints", "notebooks/_*"]

execute:
  execute_notebooks: force
  timeout: 1800
  allow_errors: false
  stderr_output: "error"

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath
    - colon_fence
    - deflist

html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  use_download_button: false
  use_fullscreen_button: false
  home_page_in_navbar: true

launch_buttons:
  notebook_interface: classic
  binderhub_url: ""
  jupyterhub_url: ""
  thebe: false
  colab_url: ""

sphinx:
  extra_extensions:
    - sphinx-mathjax-offline
    # API reference (api-reference.md): docstrings of hompc, Google style (all part of Sphinx)
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
  config:
    # -- API reference ---------------------------------------------------------------
    autodoc_member_order: bysource             # members in the order of the source
    autodoc_typehints: signature               # types in the signatures, the docstrings say the rest
    autodoc_preserve_defaults: true            # defaults as written, e.g. Parameters(), not their repr
    python_maximum_signature_line_length: 110  # longer signatures: one parameter per line
    napoleon_google_docstring: true            # hompc's docstrings are Google style ...
    napoleon_numpy_docstring: false            # ... and never NumPy style
    napoleon_use_param: false                  # "Args: a, b: ..." stays one entry, not one per name
    napoleon_use_rtype: false                  # "Returns:" text as written, no separate type line
    # The book is built offline, so intersphinx cannot fetch the inventories of other projects
    # and, with -n (nitpicky), every type of theirs in a signature would be an error. These
    # stay plain text instead:
    nitpick_ignore_regex:
      - ["py:class", '(numpy|scipy\.sparse|casadi)\..*']  # ndarray, csr_array, casadi.Function
      - ["py:class", '(collections\.abc|pathlib)\..*']    # Sequence, Callable, Path
      - ["py:class", 'hompc\..*\._\w+']                  # private classes of hompc, left out on purpose
    html_show_copyright: false
    suppress_warnings: ["mystnb.unknown_mime_type"]
    nb_execution_show_tb: true
    html_theme_options:
      search_bar_text: "Search this book..."
