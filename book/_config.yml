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
  config:
    html_show_copyright: false
    suppress_warnings: ["mystnb.unknown_mime_type"]
    nb_execution_show_tb: true
    html_theme_options:
      search_bar_text: "Search this book..."
