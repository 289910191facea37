# CPPO-PID: ClipPPOLoss with the PID Lagrangian (Stooke et al. 2020; OmniSafe CPPOPID defaults).
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_ppo_pid.yaml (docs/neural.md §presets)
name: ppo_pid
