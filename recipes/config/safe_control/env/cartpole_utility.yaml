# CartPoleCMDP with the paper's two constraints as utilities: steps outside the position bands, steps with
# |theta| <= 4 deg; thresholds on the undiscounted episode utility, E[U_k] >= b_k. A 200-step episode has
# U_k = 200 - C_k, so b = 200 - [7.6, 6.6] asks what env=cartpole asks of a whole episode; unlike the cost form,
# a shorter episode lowers U_k, so no step can meet a constraint by ending the episode (docs/neural.md §envs).
name: cartpole_utility
maker: cartpole
_target_: null
envs_per_seed: 16
steps_per_env: 200
max_episode_steps: 200
budgets: [192.4, 193.4]
sense: utility
normalize_observations: false
eval_every: 10            # the recipe's default eval_every on this task (docs/conventions.md §evaluation)
