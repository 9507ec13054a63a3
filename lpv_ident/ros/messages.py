"""Small message helpers shared by the nodes: float arrays, stamps, diagnostics."""

import array

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np


def float_array(values) -> array.array:
    """Return ``values`` (numpy or sequence) as the array.array('d') rclpy stores directly."""
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def stamp_ns(stamp) -> int:
    """Return a builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time."""
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def diagnostic_array(node, values: dict, level: bytes, message: str,
                     name: str = '') -> DiagnosticArray:
    """
    Build a one-status DiagnosticArray, named ``name`` or the node's fully qualified name.

    A multi-engine node names each engine's status after the engine (``/engine01/identifier``),
    as a one-engine node in that namespace would be named.
    """
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    status = DiagnosticStatus(level=level, name=name or node.get_fully_qualified_name(),
                              message=message, hardware_id='lpv_ident')
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    msg.status = [status]
    return msg
