"""Errors that the CLI reports as one line (``hube: error: ...``, exit code 2) instead of a traceback.

Each room defines its own exception classes. The policy room's live in modules that import torch
and LeRobot, so they are looked up only when those modules are already loaded: an exception of
theirs can only come from code that imported them.
"""

from __future__ import annotations

import sys

from lerobot_hube.datasets_cfg.clips import DatasetError
from lerobot_hube.robots.spec import RobotError
from lerobot_hube.skeleton import PoseError

USER_ERRORS: tuple[type[BaseException], ...] = (RobotError, PoseError, DatasetError, FileNotFoundError)
_LAZY_ERRORS = {
    "lerobot_hube.policies.hube.modeling_hube": ("HubeInputError",),
    "lerobot_hube.policies.hube.text_encoder": ("TextEncoderError",),
    "lerobot_hube.evaluation.references": ("EvaluationError",),
}


def user_errors() -> tuple[type[BaseException], ...]:
    """USER_ERRORS plus the error classes of the heavy rooms that this process has imported."""
    extra = [
        getattr(sys.modules[module], name)
        for module, names in _LAZY_ERRORS.items()
        if module in sys.modules
        for name in names
    ]
    return USER_ERRORS + tuple(extra)
