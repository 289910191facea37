"""Environment transforms: constraint signals (``cost``), tile-coded features and running observation
normalisation."""

from torchrl_cmdp.transforms.constraints import (
    CARTPOLE_CONSTRAINTS,
    ConstraintSignal,
    ConstraintTransform,
    ControlEffort,
    InfoCost,
    PoleAngle,
    PositionBands,
    SpeedLimit,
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
    "ControlEffort",
    "InfoCost",
    "PoleAngle",
    "PositionBands",
    "SpeedLimit",
    "TabularCost",
    "cartpole_constraints",
    "tabular_constraints",
]
