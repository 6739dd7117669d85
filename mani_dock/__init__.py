"""mani_dock: autonomous docking of a mobile robot at its charging station, as a ManiSkill3 task.

`import mani_dock` registers the task `MobileDock-v1` and the robot `giraff` with ManiSkill and
gymnasium, so `gym.make("MobileDock-v1")` works in any ManiSkill pipeline.
"""

import mani_dock.perception  # noqa: F401  (registers the "classical" and "model" detectors)
from mani_dock.task.dock_env import MobileDockEnv  # noqa: F401  (registers MobileDock-v1)
from mani_dock.task.robot import Giraff  # noqa: F401  (registers the giraff robot)

__version__ = "0.1.0"
