# sMDPO (constrained FMA-PG, docs/reference.md §5.1); its step sizes come from hyperparameters/smdpo_<estimator>.yaml
name: smdpo
state_weighting: initial  # initial: rho (reference code) | occupancy: normalised d^pi (FMA-PG theory; exact estimator only)
