# Export a seed's deterministic policy: python recipes/export.py run_dir=<dir> seed=1 (docs/conventions.md §export)
run_dir: ???                # a recipes/safe_control.py run directory (with policy.pt)
seed: ???                   # one seed of the run
policy: policy              # policy (policy.pt, the final one) | best_policy (best_policy.pt)
output: null                # null: <run_dir>/<policy>_seed<seed>.pt2
threads: 1

defaults:
  - override hydra/job_logging: stdout   # the log to the console only: nothing of Hydra's in the run directory
  - _self_

hydra:
  output_subdir: null
  run:
    dir: .
