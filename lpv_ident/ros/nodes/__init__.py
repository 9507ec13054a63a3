"""The ROS 2 nodes of lpv_ident, one small class per module (see docs/ros_interface.md)."""
