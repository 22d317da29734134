"""EvoGym tasks at 5×5 and 10×10."""

from autorobotist.tasks.envs import make_env
from autorobotist.tasks.registry import (
    SIZES,
    TASKS,
    TaskSpec,
    UnknownTaskError,
    get_task,
    parse_task_id,
)

__all__ = ["SIZES", "TASKS", "TaskSpec", "UnknownTaskError", "get_task", "make_env", "parse_task_id"]
