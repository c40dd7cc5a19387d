format: jb-book
root: intro
chapters:
  - file: notebooks/01_hierarchical_qp
  - file: notebooks/02_mpc_and_tasks
  - file: notebooks/03_conflicting_goals
  - file: notebooks/04_multiple_tasks
  - file: notebooks/05_coverage_charging
  - file: notebooks/06_formation_centroid
  - file: notebooks/07_computation_time
  - file: notebooks/08_coupled_fleets
  - file: reproduction-notes
  - file: references
  - file: your-own-fleet
  - file: api-reference
