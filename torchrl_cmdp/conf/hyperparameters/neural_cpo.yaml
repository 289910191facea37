# CPO (Achiam et al. 2017): the natural-gradient trust region with the linearised episode-cost constraints and its
# recovery step (docs/algorithms.md §CPO); no multiplier in the mix.
defaults:
  - neural_base
  - _self_
primal:
  loss: policy_gradient     # the reward surrogate -mean(r * A_r), r = pi / pi_t
actor_optimizer:
  name: cpo
  max_kl: 0.01              # delta: the trust region's radius in mean KL
  damping: 0.1
  cg_iters: 15
  backtrack_steps: 15
  backtrack_coeff: 0.8
  fisher_subsample: 1       # Fisher-vector products on every k-th sample (OpenAI baselines' TRPO: 5)
  cost_horizon: episode_length   # T of the linearised episode cost: the mean episode length (Achiam's) | steps | per_step (1, OmniSafe's)
dual:
  rule: none                # lambda stays 0: the constraints are in the step
lagrangian:
  rescale: false
