r"""ROS 2 messages of the smms bridge and bags: names, ``.msg`` definitions, DDS types, QoS.

A stock ROS 2 node (``rmw_cyclonedds_cpp``, or any DDS RMW on the same domain) finds a topic
``/a/b`` as the DDS topic ``rt/a/b`` whose type is ``pkg::msg::dds_::Type_`` and whose data are
XCDR1 (plain CDR, little-endian encapsulation ``00 01 00 00``). The types used here are stock
ROS 2 interfaces, so no package has to be built on the ROS side:

=================================  ==============================================================
ROS 2 type                         use
=================================  ==============================================================
``sensor_msgs/msg/JointState``     each arm's q (``position``), q̇ (``velocity``), τ
                                   (``effort``); the operator's force f_m (``effort``)
``std_msgs/msg/Float64MultiArray`` the virtual systems x (A × n) and the sync errors (N × n),
                                   with a two-dimensional ``layout`` (module :mod:`smms.live.ros2`)
=================================  ==============================================================

Topic names are those of ROS 2: ``/smms/<run>/<agent>/joint_states`` etc., where ``<run>`` is
the run name with ``-`` written ``_`` (ROS 2 names allow letters, digits, ``_`` and ``/``
only; :func:`ros_name`).

The DDS types (cyclonedds ``IdlStruct`` classes) are built on first use by :func:`dds_types`, so
this module imports without the ``ros2`` extra.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Any

#: the DDS topic prefix ROS 2 uses for topics (``rt/``); services and actions use others
TOPIC_PREFIX = "rt"
_EXTRA_HINT = "pip install 'smms[ros2]'"

#: ``.msg`` definitions (ROS 2 interface text, as ``ros2 interface show`` prints them without
#: comments) of the types used, with their dependencies
MSG_DEFS: dict[str, str] = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/msg/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\n"
                                   "float64[] velocity\nfloat64[] effort\n"),
    "std_msgs/msg/MultiArrayDimension": "string label\nuint32 size\nuint32 stride\n",
    "std_msgs/msg/MultiArrayLayout": "MultiArrayDimension[] dim\nuint32 data_offset\n",
    "std_msgs/msg/Float64MultiArray": "MultiArrayLayout layout\nfloat64[] data\n",
}


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/JointState`` → ``sensor_msgs::msg::dds_::JointState_``."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_name(run: str) -> str:
    """The run name as a ROS 2 name token: ``-`` → ``_``; a leading digit gets ``r``."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", str(run))
    return "r" + s if s[:1].isdigit() else s


def ros_topic(run: str, *parts: str) -> str:
    """``/smms/<run>/<parts…>`` (a ROS 2 topic name)."""
    return "/" + "/".join(("smms", ros_name(run), *parts))


def dds_topic(topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/a/b`` → ``rt/a/b``."""
    return TOPIC_PREFIX + topic


def _cyclonedds():
    try:
        import cyclonedds.idl  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"the ROS 2 bridge needs Cyclone DDS: {_EXTRA_HINT}") from exc
    import cyclonedds

    return cyclonedds


@lru_cache(maxsize=1)
def dds_types() -> dict[str, Any]:
    """``{ros type: IdlStruct class}`` of :data:`MSG_DEFS` with the ROS 2 DDS type names.

    Raises
    ------
    ImportError
        Without ``cyclonedds`` (naming the ``ros2`` extra).
    """
    _cyclonedds()
    from smms.live.ros2_types import TYPES

    return dict(TYPES)


def sensor_qos():
    """ROS 2's sensor-data QoS profile (``rmw_qos_profile_sensor_data``): best effort, keep
    last 5, volatile. A best-effort reader also matches reliable writers, so a ROS 2 node
    publishing with the default (reliable) profile reaches it."""
    _cyclonedds()
    from cyclonedds.core import Policy, Qos

    return Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5),
               Policy.Durability.Volatile)


def stamp(t: float) -> tuple[int, int]:
    """(sec, nanosec) of ``t`` seconds (``builtin_interfaces/Time``), t ≥ 0: whole seconds,
    then the fraction rounded to ns (an epoch time times 1e9 would lose ≈ 100 ns)."""
    sec = math.floor(float(t))
    ns = int(round((float(t) - sec) * 1e9))
    if ns >= 1_000_000_000:
        sec, ns = sec + 1, ns - 1_000_000_000
    return int(sec), ns


def joint_state(t: float, names: list[str], q, dq, tau, frame_id: str = "") -> Any:
    """A ``sensor_msgs/msg/JointState`` at time ``t`` (s) with position q, velocity q̇,
    effort τ."""
    T = dds_types()
    sec, nsec = stamp(t)
    H, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    return T["sensor_msgs/msg/JointState"](
        header=H(stamp=Tm(sec=sec, nanosec=nsec), frame_id=frame_id), name=list(names),
        position=[float(v) for v in q], velocity=[float(v) for v in dq],
        effort=[float(v) for v in tau])


def multi_array(dims: list[tuple[str, int]], data) -> Any:
    """A row-major ``std_msgs/msg/Float64MultiArray`` with dimensions ``[(label, size), …]``
    (stride of dimension d = the product of the sizes from d on, as the message's comment
    prescribes)."""
    T = dds_types()
    D, L = T["std_msgs/msg/MultiArrayDimension"], T["std_msgs/msg/MultiArrayLayout"]
    strides, s = [], 1
    for _, size in reversed(dims):
        s *= int(size)
        strides.append(s)
    strides.reverse()
    layout = L(dim=[D(label=lab, size=int(size), stride=st)
                    for (lab, size), st in zip(dims, strides, strict=True)], data_offset=0)
    return T["std_msgs/msg/Float64MultiArray"](layout=layout, data=[float(v) for v in data])
