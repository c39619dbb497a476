"""The robot-model protocol.

A model turns physical parameters into the parameter vector θ of property P6 and provides
batched, Numba-compilable kernels over arrays with a leading agent axis:

=========  ===========================================  ====================
paper      code                                         shape
=========  ===========================================  ====================
M(q)       ``mass(theta, q)``                           (A, n, n)
C(q, q̇)    ``coriolis(theta, q, dq)``                   (A, n, n)
G(q)       ``gravity(theta, q, g)``                     (A, n)
Y θ        ``regressor(q, dq, a, b, g)``                (A, n, p)
=========  ===========================================  ====================

with ``M a + C b − G = Y θ`` (property P6).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class RobotModel(Protocol):
    """Protocol every robot model implements (see module docstring)."""

    name: str
    n: int  #: joints
    p: int  #: dynamic parameters
    physical_keys: tuple[str, ...]

    def theta(self, params: dict[str, float]) -> np.ndarray: ...

    def mass(self, theta: np.ndarray, q: np.ndarray) -> np.ndarray: ...

    def coriolis(self, theta: np.ndarray, q: np.ndarray, dq: np.ndarray) -> np.ndarray: ...

    def gravity(self, theta: np.ndarray, q: np.ndarray, g: float) -> np.ndarray: ...

    def regressor(
        self, q: np.ndarray, dq: np.ndarray, a: np.ndarray, b: np.ndarray, g: float
    ) -> np.ndarray: ...


CHAIN_MODELS = ("urdf", "dh")


def model_names() -> tuple[str, ...]:
    """Every accepted ``plant.model``: ``planar2``, ``urdf`` (a file), ``dh`` (a table) and
    the shipped robots (:mod:`smms.robots.library`)."""
    try:
        from smms.robots.library import shipped_names
    except ImportError:  # pragma: no cover - the library ships with the package
        return ("planar2", *CHAIN_MODELS)
    return ("planar2", *CHAIN_MODELS, *shipped_names())


def get_model(name: str) -> RobotModel:
    """Return the model called ``name`` (``planar2``)."""
    from smms.robots.planar2 import Planar2

    models = {"planar2": Planar2}
    if name not in models:
        raise ValueError(f"plant.model: unknown model {name!r}; known: {sorted(models)}")
    return models[name]()
