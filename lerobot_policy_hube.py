"""LeRobot discovery hook for the `lerobot_policy_hube` distribution.

LeRobot's ``register_third_party_plugins()`` imports this module by the distribution's name;
importing it registers the ``hube`` policy config and every processor step it saves.
"""

from __future__ import annotations

import importlib

try:
    importlib.import_module("lerobot_hube.policies.hube")
except ModuleNotFoundError as exc:  # the policy room is not built in this checkout yet
    if exc.name is None or not exc.name.startswith("lerobot_hube.policies.hube"):
        raise
