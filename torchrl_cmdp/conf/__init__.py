"""Hydra configs shared by every recipe (``hydra.searchpath: [pkg://torchrl_cmdp.conf]``): the launchers."""
