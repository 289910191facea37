"""What the recipes run beside the library: the Hydra job wrapper and launchers, the paper's report, its claims,
selection rules, figures and grids (docs/conventions.md §layout). ``import torchrl_cmdp`` never imports it."""
