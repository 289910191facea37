# sMDPO with tile-coded linear policies (docs/reference.md §5)
# its defaults (the paper's Table 3) are in torchrl_cmdp/conf/hyperparameters/cartpole_smdpo.yaml
name: smdpo
