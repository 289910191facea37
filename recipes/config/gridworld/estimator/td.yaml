# model-free: TD(0)/SARSA from samples, reset every iteration (docs/reference.md §3); n per pair is the top-level n_samples
name: td
sampler: generative  # generative: uniform (s, a), s' ~ P, a' ~ pi_t (the reference code) | collector: on-policy TorchRL collector
step_size: 0.01      # TD alpha, in (0, 1]
block_size: null     # updates applied together per batch entry; null: 2 |S| |A| (see TDEstimator)
chunk_size: 50000    # transitions per batch entry held in the replay buffer at once
