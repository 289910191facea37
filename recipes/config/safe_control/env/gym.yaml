# Any gymnasium env with its cost (docs/neural.md §bring your own env):
#   env=gym env.id=HalfCheetah-v4 env.cost=velocity              Safety-Gymnasium's velocity cost
#   env=gym env.id=my_module:MyEnv-v0 env.cost=info:cost env.budgets=[10]   the info["cost"] the env reports
# The seeds of a run are one batch: one vector env of seeds × envs_per_seed copies.
name: gym
maker: gym
_target_: null
id: HalfCheetah-v4
cost: velocity              # velocity | info:<key>
envs_per_seed: 8
steps_per_env: 1000
budgets: [25.0]
v_max: null                 # cost=velocity: null takes Safety-Gymnasium's threshold of the id
effort_threshold: null      # cost=velocity: a second cost 1[|a|^2 > threshold] (then two budgets)
max_episode_steps: null     # null: the env's own time limit
normalize_observations: true
eval_every: 25            # the recipe's default eval_every on this task (docs/conventions.md §evaluation)
