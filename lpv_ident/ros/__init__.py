"""
The ROS 2 interface around the core.

Nodes, message codecs, the node-independent stages, bags, replay and the runner. The codecs,
stages, bag and replay modules import no rclpy, so that the offline replay runs the very code
of the nodes.
"""
