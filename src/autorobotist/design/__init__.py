"""Robot bodies: the voxel grid, validity, repair and operators."""

from autorobotist.design.body import ACTUATORS, BODY_VOXELS, Body, BodyFormatError, Voxel
from autorobotist.design.ops import MutationFailed, mutate, sample_body, upsample
from autorobotist.design.validity import (
    InvalidBodyError,
    RepairResult,
    Violation,
    check,
    is_valid,
    repair,
    require_valid,
)

__all__ = [
    "ACTUATORS",
    "BODY_VOXELS",
    "Body",
    "BodyFormatError",
    "InvalidBodyError",
    "MutationFailed",
    "RepairResult",
    "Violation",
    "Voxel",
    "check",
    "is_valid",
    "mutate",
    "repair",
    "require_valid",
    "sample_body",
    "upsample",
]
