name: optuna
best_params:
  algorithm.primal.eta: 1.6859840426083905
  algorithm.primal.kl_estimator: log_ratio
  algorithm.primal.clip_epsilon: 0.27497983276979204
  algorithm.actor_optimizer.lr: 0.0009053343542479202
  algorithm.epochs: 20
  algorithm.minibatch_size: 250
  algorithm.target_kl: 0.02
  algorithm.lagrangian.rescale: true
best_value: 849.7134834347992
