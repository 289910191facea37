# Evaluate a trained run's policies: python recipes/evaluate.py run_dir=<dir> episodes=10 (docs/conventions.md §evaluation)
run_dir: ???                # a recipes/safe_control.py run directory (with policy.pt)
episodes: 10                # evaluation episodes per seed (one per env, from the seeds' evaluation streams)
exploration: deterministic  # deterministic: the mean action (the mode of a categorical one) | random: a sample
seeds: null                 # null: every seed of the run; else a list of its seeds
policies: [policy, best_policy]   # policy.pt (final) and best_policy.pt (best feasible, when the run kept one)
env_overrides: {}          # settings merged into the run's env (e.g. +env_overrides.max_episode_steps=500)
video: false                # true: an mp4 of each seed's first evaluation episode in <run_dir>/videos/
fps: 30
threads: 1

defaults:
  - override hydra/job_logging: stdout   # the log to the console only: nothing of Hydra's in the run directory
  - _self_

hydra:
  output_subdir: null
  run:
    dir: .
