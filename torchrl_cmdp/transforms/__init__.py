"""Environment transforms: constraint signals (``cost``) and tile-coded features."""

from torchrl_cmdp.transforms.constraints import (
    CARTPOLE_CONSTRAINTS,
    ConstraintSignal,
    ConstraintTransform,
    PoleAngle,
    PositionBands,
    TabularCost,
    cartpole_constraints,
    tabular_constraints,
)
from torchrl_cmdp.transforms.normalization import RunningObservationNorm

__all__ = [
    "RunningObservationNorm",
    "CARTPOLE_CONSTRAINTS",
    "ConstraintSignal",
    "ConstraintTransform",
    "PoleAngle",
    "PositionBands",
    "TabularCost",
    "cartpole_constraints",
    "tabular_constraints",
]
