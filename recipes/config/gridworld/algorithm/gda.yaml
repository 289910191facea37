# GDA (NPG primal-dual, Ding et al. 2020; docs/reference.md §5.2); step sizes in hyperparameters/gda_<estimator>.yaml
name: gda
