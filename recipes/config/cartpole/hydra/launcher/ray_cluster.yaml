# A Ray cluster (needs `pip install hydra-ray-launcher`, which brings ray): one Ray task per sweep point.
defaults:
  - ray

ray:
  init:
    address: auto
  remote:
    num_cpus: 2
