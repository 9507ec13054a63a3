"""
ROS 2 nodes of lpv_ident: thin translators between messages/parameters and the plain cores.

Shared here: the QoS profiles of the topic contract, parameter declaration with descriptors and
validation, message helpers, and :func:`run` with the Jazzy ``main()`` shape that every node
module's ``main`` calls.
"""

import array
import gc
import os
import sys
from typing import Callable, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lpv_ident.validation import InputError
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

#: Samples as published: reliable and transient local (the last 1000 are kept), so that a
#: subscriber matched a moment after the publisher started still gets the first samples.
SAMPLE_PUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Forecasts, errors: reliable, volatile, deep enough for bursts at 1 kHz.
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
#: Subscriptions of forecasts and errors: reliable, volatile, every message kept.
STREAM_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.VOLATILE)
#: Per-signal plotting topics and diagnostics: reliable, shallow.
PLOT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def model_pub_qos(depth: int = 1000) -> QoSProfile:
    """
    Return the QoS of the model publisher: transient local, the last ``depth`` models kept.

    A late joiner gets the latest model at once (after the kept older ones) and a consumer
    matched a moment late at start-up loses none (identifier parameter model_history_depth).
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


MODEL_PUB_QOS = model_pub_qos()
#: Subscribers keep every message (KEEP_ALL): a consumer that falls behind lags, never loses.
#: Models as subscribed: transient local (gets the latest at once).
MODEL_SUB_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)


def sample_sub_qos(durability: str) -> QoSProfile:
    """Return the sample subscription QoS: ``transient_local`` (default) or ``volatile``."""
    policy = (DurabilityPolicy.TRANSIENT_LOCAL if durability == 'transient_local'
              else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000,
                      reliability=ReliabilityPolicy.RELIABLE, durability=policy)


def declare_sample_durability(node) -> str:
    """Declare ``sample_durability``: volatile for sample publishers that offer only that."""
    return declare(node, 'sample_durability', 'transient_local',
                   'Durability requested on the sample topic: transient_local (gets the '
                   'samples published just before matching) or volatile (for publishers '
                   'offering volatile only)', one_of('transient_local', 'volatile'))


class ParameterError(InputError):
    """A node parameter has an invalid value; the message names it."""


def declare(node, name: str, default, description: str,
            check: Optional[Callable] = None, dynamic: bool = False):
    """
    Declare parameter ``name`` with a descriptor, read it once and validate it.

    ``check(value)`` returns an error text (or None); a bad value raises
    :class:`ParameterError` naming the parameter. ``dynamic`` allows any type (converted by the
    caller's own validation, e.g. an int given for a float).
    """
    descriptor = ParameterDescriptor(description=description, dynamic_typing=dynamic)
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except Exception as exc:  # noqa: B902 rclpy raises several types for a bad override
        raise ParameterError(f'parameter {name!r}: {exc}') from exc
    if check is not None:
        problem = check(value)
        if problem:
            raise ParameterError(f'parameter {name!r} = {value!r}: {problem}')
    return value


def positive(value) -> Optional[str]:
    """Check a number is > 0."""
    return None if isinstance(value, (int, float)) and value > 0 else 'must be > 0'


def non_negative(value) -> Optional[str]:
    """Check a number is >= 0."""
    return None if isinstance(value, (int, float)) and value >= 0 else 'must be >= 0'


def one_of(*allowed) -> Callable:
    """Return a check that the value is one of ``allowed``."""
    def check(value):
        return None if value in allowed else f'must be one of {list(allowed)}'
    return check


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


def diagnostic_array(node, values: dict, level: bytes, message: str) -> DiagnosticArray:
    """Build a one-status DiagnosticArray named after the node's fully qualified name."""
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    status = DiagnosticStatus(level=level, name=node.get_fully_qualified_name(),
                              message=message, hardware_id='lpv_ident')
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    msg.status = [status]
    return msg


def use_sim_time(node) -> bool:
    """Return the node's ``use_sim_time`` (declared by rclpy itself)."""
    return bool(node.get_parameter('use_sim_time').value)


#: Environment variable choosing the executor of a node process: ``events`` (default) or
#: ``single``.
EXECUTOR_ENV = 'LPV_IDENT_EXECUTOR'
EXECUTORS = ('events', 'single')
#: Longest wait of one spin_once (s): how soon a node notices ``exit_requested``.
SPIN_TIMEOUT_S = 0.1


def make_executor(kind: Optional[str] = None, context=None) -> Executor:
    """
    Return the executor a node process spins on.

    ``events`` (the default) is rclpy's EventsExecutor (``rclpy.experimental``, in Jazzy since
    rclpy 7.1.4): its event queue lives in C++ and costs about a third of the
    SingleThreadedExecutor's CPU per received message here (bench/bench_pipeline.py compares
    the two). ``single`` is the classic SingleThreadedExecutor (also the fallback when rclpy
    has no EventsExecutor). ``kind`` defaults to the ``LPV_IDENT_EXECUTOR`` environment
    variable; an unknown name raises ValueError.
    """
    kind = kind or os.environ.get(EXECUTOR_ENV) or 'events'
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: must be one of {list(EXECUTORS)}')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:   # rclpy older than Jazzy's 7.1.4
            rclpy.logging.get_logger('lpv_ident').warning(
                'rclpy has no EventsExecutor; using the SingleThreadedExecutor')
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def _refuse_to_start(node_class, what: str, exc: Exception) -> None:
    """Log why the node cannot start, shut rclpy down and exit with status 2."""
    rclpy.logging.get_logger(node_class.NODE_NAME).fatal(f'{what}: {exc}')
    rclpy.try_shutdown()
    sys.exit(2)


def run(node_class, args: Optional[Sequence[str]] = None) -> None:
    """
    Run one node in the Jazzy ``main()`` shape; an invalid parameter exits with status 2.

    ``rclpy.init`` (which also installs the SIGINT/SIGTERM handlers), build the node before
    ``try``, freeze the start-up objects out of the garbage collector, spin on
    :func:`make_executor` (the kind the node class names in ``EXECUTOR``, if
    any, else the environment's) until shutdown (Ctrl-C, SIGTERM) or until the node
    sets ``exit_requested``, and always destroy the node and shut down. The loop is made of
    ``spin_once`` calls because the EventsExecutor's ``spin()`` does not return on SIGINT.
    """
    rclpy.init(args=args)
    try:
        executor = make_executor(getattr(node_class, 'EXECUTOR', None))
    except ValueError as exc:
        _refuse_to_start(node_class, 'invalid setting', exc)
    try:
        node = node_class()
    except ParameterError as exc:
        _refuse_to_start(node_class, 'invalid parameter', exc)
    # A full garbage collection scans every object made at import and start-up (rclpy, numpy,
    # numba: 10-30 ms here), a stall that queues 10-30 samples at 1 kHz. Freezing them keeps
    # collections to the objects made while running.
    gc.collect()
    gc.freeze()
    try:
        executor.add_node(node)
        while rclpy.ok() and not getattr(node, 'exit_requested', False):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # Node first, executor last: shutting the executor down first crashed the recorder
        # (SIGSEGV) now and then while it closed its bag.
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
