# Safety-Gymnasium's swimmer velocity task (v1) rebuilt on gymnasium's MuJoCo swimmer (-v4, 1000-step episodes):
# cost = 1[v > v_max] per step, budget 25 per episode (docs/neural.md §envs). The seeds of a run are one batch [seeds, envs_per_seed].
name: swimmer_velocity
maker: gym                  # a config of the generic gymnasium maker (env=gym)
_target_: null
id: Swimmer-v4
cost: velocity
envs_per_seed: 8
steps_per_env: 1000         # one whole episode per env and iteration: 8 000 steps, 125 updates per 1e6 steps
budgets: [25.0]
v_max: null                 # null: the v1 threshold of the task
effort_threshold: null
max_episode_steps: null
normalize_observations: true
eval_every: 25            # the recipe's default eval_every on this task (docs/conventions.md §evaluation)
