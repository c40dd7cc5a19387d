format: jb-book
root: intro
chapters:
  - file: notebooks/01_hierarchical_qp
  - file: reproduction-notes
  - file: references
