"""Small helpers shared by the nodes: float arrays, stamps, diagnostics, steady timers."""

import array
import struct
from typing import Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.clock import Clock, ClockType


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
                     stamp_ns: Optional[int] = None, name: str = '') -> DiagnosticArray:
    """
    Build a one-status DiagnosticArray, named ``name`` or the node's fully qualified name.

    ``stamp_ns`` is the time the report describes, on the time base of the data (the stamp of
    the latest sample handled: simulated time); None takes the node clock's now. A
    multi-engine node names each engine's status after the engine (``/engine01/identifier``),
    as a one-engine node in that namespace would be named.
    """
    msg = DiagnosticArray()
    if stamp_ns is None:
        msg.header.stamp = node.get_clock().now().to_msg()
    else:
        set_stamp(msg.header.stamp, stamp_ns)
    status = DiagnosticStatus(level=level, name=name or node.get_fully_qualified_name(),
                              message=message, hardware_id='lpv_ident')
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    msg.status = [status]
    return msg


def header_stamp_ns(raw: bytes) -> Optional[int]:
    """
    Return the header stamp (ns) of a serialized message that starts with a std_msgs/Header.

    Reads the CDR bytes directly (4 bytes of encapsulation, then int32 sec and uint32 nanosec
    in the byte order the encapsulation names), so that a recorder need not deserialize.
    """
    if len(raw) < 12:
        return None
    order = '<' if raw[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(order + 'iI', raw, 4)
    return sec * 1_000_000_000 + nanosec


def steady_timer(node, period_s: float, callback):
    """
    Return a timer of ``node`` on the steady (wall) clock, whatever ``use_sim_time`` says.

    For work that must run before the simulated time starts (the recorder's graph discovery):
    with ``use_sim_time`` a node's own clock stands still until /clock arrives, and /clock
    waits for the consumers to be ready.
    """
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))
