format: jb-book
root: intro
chapters:
  - file: notebooks/01_hierarchical_qp
  - file: notebooks/02_mpc_and_tasks
  - file: reproduction-notes
  - file: references
