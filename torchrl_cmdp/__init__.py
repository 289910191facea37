"""torchrl_cmdp: constrained MDPs for TorchRL — sMDPO, GDA and CBP primal-dual methods (see README.md).

Sub-packages: ``constraints`` (declarations), ``envs``, ``transforms``, ``exact`` (evaluation and LPs),
``estimators``, ``modules`` (policies, multipliers), ``objectives`` (losses and primal updates), ``trainers``
and ``analysis`` (tables, selection, figures, report).
"""

from torchrl_cmdp.constraints import Constraint, ConstraintSet

__version__ = "0.1.0"

__all__ = ["Constraint", "ConstraintSet", "__version__"]
