"""Plants a robot node drives without integrating them: the :class:`RobotInterface` seam and
its first implementation, MuJoCo (``plant.engine = "mujoco"``)."""

from smms.plants.interface import RobotInterface

__all__ = ["RobotInterface"]
