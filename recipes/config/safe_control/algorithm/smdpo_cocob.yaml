# sMDPO primal with CBP's parameter-free dual (COCOB coin betting; no dual step size).
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_smdpo_cocob.yaml (docs/neural.md §presets)
name: smdpo_cocob
