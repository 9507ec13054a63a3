"""
A consumer of engines' models for tests across hosts: ``python remote_consumer.py T1,T2 N S``.

Subscribes each topic (reliable, transient local, serialized) and prints, as JSON, the sample
indices of the models received per topic once every topic has N of them or S seconds passed.
"""

import json
import sys
import time

from lpv_ident.ros.cdr import MultiArrayReader
from lpv_ident.ros.qos import MODEL_SUB_QOS
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray


def main(argv) -> None:
    """Collect, then print ``{topic: [k, ...]}``."""
    topics, want, timeout = argv[0].split(','), int(argv[1]), float(argv[2])
    rclpy.init()
    node = Node('remote_consumer')
    got = {topic: [] for topic in topics}
    reader = MultiArrayReader()

    def keep(topic):
        return lambda raw: got[topic].append(int(reader.read(raw)[1][1]))
    for topic in topics:
        node.create_subscription(Float64MultiArray, topic, keep(topic), MODEL_SUB_QOS, raw=True)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not all(len(v) >= want for v in got.values()):
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(got), flush=True)


if __name__ == '__main__':
    main(sys.argv[1:])
