"""Hydra configs every recipe finds through ``hydra.searchpath: [pkg://reproduction.conf]``: the launchers
(``hydra/launcher=slurm|ray_cluster``) and the paper's grids (``grids/``), shared by the sweeps and the report."""
