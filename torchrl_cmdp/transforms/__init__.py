"""Environment transforms: constraint signals (``cost``) and tile-coded features."""

from torchrl_cmdp.transforms.constraints import (
    CARTPOLE_CONSTRAINTS,
    ConstraintSignal,
    ConstraintTransform,
    PoleAngle,
    PositionBands,
    cartpole_constraints,
)

__all__ = [
    "CARTPOLE_CONSTRAINTS",
    "ConstraintSignal",
    "ConstraintTransform",
    "PoleAngle",
    "PositionBands",
    "cartpole_constraints",
]
