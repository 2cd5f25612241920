format: jb-book
root: book/intro
chapters:
  - file: book/chapters/00_quick_start
  - file: book/chapters/01_memory_graph
  - file: book/chapters/02_graph_convolution
  - file: book/chapters/03_topological_priors
  - file: book/chapters/04_learned_priors
  - file: book/chapters/05_memory_models
  - file: book/chapters/06_ppo_with_memory
  - file: book/chapters/07_stateless_cartpole
  - file: book/chapters/08_concentration
  - file: book/chapters/09_navigation
  - file: book/chapters/10_reading_memory_graphs
  - file: book/chapters/11_why_gcm_is_cheap
  - file: book/chapters/12_gcm_in_your_project
  - file: book/chapters/13_what_reproduced
  - file: book/chapters/a1_navigation_world
  - file: book/chapters/a2_navigation_runs
  - file: book/chapters/a3_concentration_runs
  - file: book/chapters/a4_memory_internals
  - file: book/chapters/a5_cartpole_harness
  - file: book/notation
  - file: book/references
  - file: book/api
