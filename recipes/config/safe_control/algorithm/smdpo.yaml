# sMDPO: the KL-regularised FMA-PG surrogate, m epochs of Adam over minibatches; projected-gradient dual.
# its defaults are in torchrl_cmdp/conf/hyperparameters/neural_smdpo.yaml (docs/neural.md §presets)
name: smdpo
