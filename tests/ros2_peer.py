"""An independent ROS 2 peer for tests/test_ros2_bridge.py: plain Cyclone DDS with the ROS 2
interface definitions written out here from the ROS 2 sources (sensor_msgs/msg/JointState.msg,
std_msgs/msg/Float64MultiArray.msg, …) — no smms code is imported.

    python ros2_peer.py listen RUN SECONDS A,B OUT  one JSON line per sample into OUT, then
                                                the topics seen (until SECONDS or a line on
                                                stdin)
                                                (the builtin DCPSPublication reader of
                                                cyclonedds 11.0.1 segfaults here: not used)
    python ros2_peer.py drive RUN SECONDS F...  publish JointState effort = F at 200 Hz
                                                (ROS 2's default QoS: reliable, keep last 10)
                                                once a line "go S" arrives on stdin, for S s
"""

import json
import os
import sys
import threading
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, int32, sequence, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
    label: str
    size: uint32
    stride: uint32


@dataclass
class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
    dim: sequence[MultiArrayDimension]
    data_offset: uint32


@dataclass
class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
    layout: MultiArrayLayout
    data: sequence[float64]


def listen(dp, run, seconds, agents, out):
    qos = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10000))
    readers = {}
    for a in agents:
        tp = f"rt/smms/{run}/{a}/joint_states"
        readers[tp] = DataReader(dp, Topic(dp, tp, JointState), qos=qos)
    for name in ("virtual_states", "sync_errors"):
        tp = f"rt/smms/{run}/{name}"
        readers[tp] = DataReader(dp, Topic(dp, tp, Float64MultiArray), qos=qos)
    seen = {}
    print(json.dumps({"ready": True}), flush=True)
    stop = threading.Event()  # a line on stdin (or its end) stops listening
    threading.Thread(target=lambda: (sys.stdin.readline(), stop.set()), daemon=True).start()
    end = time.time() + seconds
    with open(out, "w") as fh:
        while True:
            last = stop.is_set() or time.time() >= end
            for tp, r in readers.items():
                for s in r.take(N=1000):
                    if isinstance(s, JointState):
                        rec = {"topic": tp, "sec": s.header.stamp.sec,
                               "nanosec": s.header.stamp.nanosec, "name": list(s.name),
                               "position": list(s.position), "velocity": list(s.velocity),
                               "effort": list(s.effort)}
                    elif isinstance(s, Float64MultiArray):
                        rec = {"topic": tp, "dims": [[d.label, d.size, d.stride]
                                                     for d in s.layout.dim],
                               "data": list(s.data)}
                    else:
                        continue
                    fh.write(json.dumps(rec) + "\n")
                    seen[tp] = type(s).__idl_typename__
            if last:  # one more pass after the stop: nothing left in the readers
                break
            time.sleep(0.01)
        fh.write(json.dumps({"topics": seen}) + "\n")


def drive(dp, run, seconds, force):
    tp = Topic(dp, f"rt/smms/{run}/master/operator", JointState)
    w = DataWriter(dp, tp, qos=Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000),
                                   Policy.History.KeepLast(10)))
    print(json.dumps({"ready": True}), flush=True)
    go = sys.stdin.readline().split()  # "go S": drive for S seconds from now
    end = time.time() + (float(go[1]) if len(go) == 2 else seconds)
    sent = 0
    while time.time() < end:
        ns = time.time_ns()
        w.write(JointState(Header(Time(ns // 10**9, ns % 10**9), ""), [], [], [], force))
        sent += 1
        time.sleep(0.005)
    print(json.dumps({"sent": sent}), flush=True)


if __name__ == "__main__":
    mode, run, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    dp = DomainParticipant(int(os.environ.get("ROS_DOMAIN_ID", "0")))  # as a ROS 2 node
    if mode == "listen":
        listen(dp, run, seconds, sys.argv[4].split(","), sys.argv[5])
    else:
        drive(dp, run, seconds, [float(v) for v in sys.argv[4:]])
