# sMDPO: the KL-regularised FMA-PG surrogate, m epochs of Adam over minibatches; projected-gradient dual.
# eta, the clip, the epochs, the target KL and the rescale are the search's best trial on HalfCheetah velocity
# (benchmarks/results/smdpo_search.md; docs/neural.md §search). Minibatches of 800 at lr 2e-3 (the search's: 250 at
# 1e-3) take 4x fewer Adam steps, 3x less time per run at the same return (docs/neural.md §speed); 800 divides
# CartPole's 3200 samples per seed too
defaults:
  - neural_base
  - _self_
primal:
  loss: smdpo
  eta: 2.45                 # functional step size; 1/eta weighs the KL term (a strong KL term holds the policy's spread)
  kl_estimator: ratio       # ratio: (r - 1) - log r (SPMA) | log_ratio: the paper's (A + 1/eta) log r
  clip_epsilon: 0.29        # PPO's pessimistic bound on r in [1 - eps, 1 + eps] (docs/algorithms.md §sMDPO) | null: unbounded
actor_optimizer:
  name: adam
  lr: 2.0e-3
epochs: 20
minibatch_size: 800
target_kl: 0.05
dual:
  rule: gradient
  lr: 0.05
