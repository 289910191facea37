# CartPoleCMDP (torch-native, [seeds, envs_per_seed]) with the paper's two constraints as per-step indicator
# costs: steps in the position bands, steps with |theta| > 4 deg; budgets on the undiscounted episode cost.
name: cartpole
maker: cartpole
_target_: null             # a maker of your own: env._target_=my_module.make_env (called with these settings)
envs_per_seed: 16
steps_per_env: 200          # one 200-step horizon per iteration; envs reset at each iteration
max_episode_steps: 200
budgets: [7.6, 6.6]
sense: cost                 # cost: J <= budget; utility: the paper's form, J >= budget (env=cartpole_utility)
normalize_observations: false
eval_every: 10            # the recipe's default eval_every on this task (docs/conventions.md §evaluation)
