# HalfCheetah velocity plus a control-effort cost 1[|a|^2 > 3] (mean squared action > 0.5), each with its own
# budget and multiplier: two constraints at once (docs/neural.md §envs). The seeds of a run are one batch [seeds, envs_per_seed].
name: halfcheetah_velocity_effort
maker: gym                  # a config of the generic gymnasium maker (env=gym)
_target_: null
id: HalfCheetah-v4
cost: velocity
envs_per_seed: 8
steps_per_env: 1000
budgets: [25.0, 100.0]
v_max: null
effort_threshold: 3.0
max_episode_steps: null
normalize_observations: true
eval_every: 25            # the recipe's default eval_every on this task (docs/conventions.md §evaluation)
