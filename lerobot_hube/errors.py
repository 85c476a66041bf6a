"""Errors that the CLI reports as one line (``hube: error: ...``, exit code 2) instead of a traceback.

Each room defines its own exception classes; they are listed here so the CLI knows them all.
"""

from __future__ import annotations

from lerobot_hube.datasets_cfg.clips import DatasetError
from lerobot_hube.robots.spec import RobotError
from lerobot_hube.skeleton import PoseError

USER_ERRORS: tuple[type[BaseException], ...] = (DatasetError, RobotError, PoseError, FileNotFoundError)
