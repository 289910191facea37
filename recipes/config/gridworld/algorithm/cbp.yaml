# CBP (coin-betting primal-dual, Jain et al. 2022; docs/reference.md §5.3)
# its defaults (the paper's Tables 1-2) are in torchrl_cmdp/conf/hyperparameters/gridworld_cbp_<estimator>.yaml
name: cbp
