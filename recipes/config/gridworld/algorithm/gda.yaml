# GDA (NPG primal-dual, Ding et al. 2020; docs/reference.md §5.2)
# its defaults (the paper's Tables 1-2) are in torchrl_cmdp/conf/hyperparameters/gridworld_gda_<estimator>.yaml
name: gda
