"""LeRobot discovery hook for the `lerobot_policy_hube` distribution.

LeRobot's ``register_third_party_plugins()`` imports this module by the distribution's name;
importing it registers the ``hube`` policy config (``--policy.type=hube``) and every processor step
its pipelines save (``hube_situation_embedding``), so checkpoints reload with their processors.
"""

import lerobot_hube.policies.hube  # noqa: F401  (import registers the config and processor steps)
