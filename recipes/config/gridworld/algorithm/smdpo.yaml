# sMDPO (constrained FMA-PG; docs/reference.md §5.1)
# its defaults (the paper's Tables 1-2) are in torchrl_cmdp/conf/hyperparameters/gridworld_smdpo_<estimator>.yaml
name: smdpo
