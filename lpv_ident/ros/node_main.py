"""The process around one node: executor choice and the Jazzy ``main()`` shape (:func:`run`)."""

import gc
import os
import sys
from typing import Optional, Sequence

from lpv_ident.ros.parameters import ParameterError
import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor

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
