"""torchrl_cmdp: constrained MDPs for TorchRL — sMDPO, GDA and CBP primal-dual methods (see README.md).

Sub-packages: ``constraints`` (declarations), ``optim`` (coin betting, natural gradient, CPO's step),
``objectives`` (TorchRL losses: sMDPO, the Lagrangian policy gradient, the dual loss, the critics), ``transforms``
(constraint signals), ``envs`` (tabular, CartPole, any gymnasium env), ``exact`` (evaluation and LPs),
``modules`` (policies, networks, multipliers and dual rules), ``estimators``, ``updates`` (primal steps),
``algorithms`` (the registry), ``trainers``, ``io`` (run files, checkpoints, loggers), ``analysis`` and ``apps``
(the paper's tables, selection rules, figures and report).
"""

from torchrl_cmdp.constraints import Constraint, ConstraintSet

__version__ = "0.1.0"

__all__ = ["Constraint", "ConstraintSet", "__version__"]
