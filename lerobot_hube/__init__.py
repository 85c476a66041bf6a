"""lerobot-hube: the HuBE method (arXiv 2508.19002) as a LeRobot policy plugin.

Rooms: ``skeleton`` (keypoints, bones, quaternions), ``robots`` (specs, models, CLIK, MuJoCo),
``datasets_cfg`` (HPose), ``policies`` (the ``hube`` LeRobot policy), ``evaluation`` (closed loop,
metrics, reports).
"""

__version__ = "0.1.0"
