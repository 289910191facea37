# sMDPO (constrained FMA-PG, SPEC §5.1); its step sizes come from hyperparameters/smdpo_<estimator>.yaml
name: smdpo
state_weighting: initial  # initial: rho (seed code) | occupancy: normalised d^pi (FMA-PG theory; exact estimator only)
