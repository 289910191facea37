# An existing Ray cluster (pip install -e ".[ray]"; docs/scaling.md): one Ray task per sweep job.
#   ray start --head --port=6379 --num-cpus=<n>           # on the head node
#   ray start --address=<head-ip>:6379                    # on every other node
#   python recipes/<recipe>.py -m ... hydra/launcher=ray_cluster hydra.launcher.ray.init.address=<head-ip>:6379
defaults:
  - ray

ray:
  init:
    address: auto           # the cluster this machine belongs to (after `ray start`)
    object_store_memory: null  # set by the cluster; the plugin's local default is refused by an existing one
  remote:
    num_cpus: 1             # CPUs reserved per job; the recipes' threads= should match
