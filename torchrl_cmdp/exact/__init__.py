"""Exact tools for known tabular CMDPs: batched policy evaluation and occupancy-measure LPs."""

from torchrl_cmdp.exact.evaluation import PolicyEvaluator, evaluate_policies
from torchrl_cmdp.exact.lp import (
    CMDPSolution,
    InfeasibleConstraintError,
    best_constraint_values,
    check_strictly_feasible,
    dual_bound,
    joint_slater_slack,
    slater_slack,
    solve_cmdp,
    solve_unconstrained,
)

__all__ = [
    "CMDPSolution",
    "InfeasibleConstraintError",
    "PolicyEvaluator",
    "best_constraint_values",
    "check_strictly_feasible",
    "dual_bound",
    "evaluate_policies",
    "joint_slater_slack",
    "slater_slack",
    "solve_cmdp",
    "solve_unconstrained",
]
