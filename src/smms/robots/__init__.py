"""Robot models: the Euler-Lagrange plants of the master and the slaves (paper eqs. (1)-(2))."""

from smms.robots.base import RobotModel, get_model
from smms.robots.planar2 import Planar2

__all__ = ["RobotModel", "Planar2", "get_model"]
