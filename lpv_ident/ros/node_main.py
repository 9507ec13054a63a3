"""
The process around one node (:func:`run`): start-up, executor, and a shutdown that never aborts.

Exit statuses of a node process (docs/ros_interface.md): 0 after a stop signal (SIGINT,
SIGTERM) at any moment or after the node asked to end (``exit_requested``); 2 when it cannot
start (invalid parameter, unknown parameter, unreadable parameters file, unknown executor); 1
when its end took longer than :data:`SHUTDOWN_DEADLINE_S` (every thread's traceback printed).
"""

import faulthandler
import gc
import os
import sys
from typing import Optional, Sequence

from lpv_ident.ros.parameters import ParameterError
from lpv_ident.utils.stop_signals import STOP
import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.signals import SignalHandlerOptions
import yaml

#: Environment variable choosing the executor of a node process: ``events`` (default) or
#: ``single``.
EXECUTOR_ENV = 'LPV_IDENT_EXECUTOR'
EXECUTORS = ('events', 'single')
#: Longest wait of one spin_once (s): how soon a node notices a stop signal or exit_requested.
SPIN_TIMEOUT_S = 0.1
#: Exit status of a node that cannot start.
EXIT_START_FAILED = 2
#: Longest the end of a node process may take, s: teardown (state save, bag close, DDS) and
#: interpreter finalization. Past it the process prints every thread's traceback and exits
#: with status 1 (faulthandler's watchdog, a C thread that works while Python finalizes), so
#: that a hang shows where it is instead of waiting for ``ros2 launch``'s SIGKILL (10 s after
#: its SIGINT: stop signals are ignored once the process is ending).
SHUTDOWN_DEADLINE_S = 8.0


class StartError(Exception):
    """The node cannot start (bad arguments, file or setting); the message says why."""


def executor_kind(kind: Optional[str] = None) -> str:
    """Return the executor kind: ``kind``, else ``LPV_IDENT_EXECUTOR``, else ``events``."""
    kind = kind or os.environ.get(EXECUTOR_ENV) or 'events'
    if kind not in EXECUTORS:
        raise ValueError(f'{EXECUTOR_ENV}={kind!r}: must be one of {list(EXECUTORS)}')
    return kind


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
    if executor_kind(kind) == 'events':
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:   # rclpy older than Jazzy's 7.1.4
            rclpy.logging.get_logger('lpv_ident').warning(
                'rclpy has no EventsExecutor; using the SingleThreadedExecutor')
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def check_params_files(argv: Sequence[str]) -> None:
    """
    Raise :class:`StartError` naming the first ``--params-file`` that cannot be used.

    Checked before rcl reads them, so that the reason is one line: the file cannot be read, is
    not YAML, or is not ``node_name: {ros__parameters: {...}}`` sections.
    """
    for flag, path in zip(argv, argv[1:]):
        if flag != '--params-file':
            continue
        try:
            with open(path, 'rb') as stream:
                document = yaml.safe_load(stream)
        except OSError as exc:
            raise StartError(f'cannot read parameters file {path!r}: {exc.strerror}') from None
        except yaml.YAMLError as exc:
            where = getattr(exc, 'problem_mark', None)
            at = f' (line {where.line + 1})' if where is not None else ''
            problem = getattr(exc, 'problem', None) or type(exc).__name__
            raise StartError(f'cannot parse parameters file {path!r}{at}: {problem}') from None
        sections = document if isinstance(document, dict) else None
        if not sections or not all(isinstance(section, dict) and isinstance(
                section.get('ros__parameters'), dict) for section in sections.values()):
            raise StartError(f'parameters file {path!r}: expected node_name: '
                             '{ros__parameters: {name: value, ...}} sections')


def _init_error(exc: Exception) -> StartError:
    """Turn rcl's argument errors (a YAML syntax error, a malformed -p) into one line."""
    text = str(exc).split(', at /')[0].replace('\n', ' ')
    if 'params file' in text:
        return StartError(f'cannot parse parameters file: {text}')
    return StartError(f'invalid ROS arguments: {text}')


def _log(node_class, level: str, message: str) -> None:
    getattr(rclpy.logging.get_logger(node_class.NODE_NAME), level)(message)


def run(node_class, args: Optional[Sequence[str]] = None) -> int:
    """
    Run one node until a stop signal or its own end; return the process exit status.

    1. Take over SIGINT/SIGTERM (:data:`~lpv_ident.utils.stop_signals.STOP`), check the
       parameters files and the executor setting, and run ``node_class.prepare()`` (the
       kernel compilation, seconds on a first start) before any ROS entity exists: a signal
       here ends the process at once (status 0), and the graph never shows a half-started
       node.
    2. ``rclpy.init`` without rclpy's signal handlers (they shut the context down under the
       running node and raise KeyboardInterrupt inside C++ callbacks, which aborts), build the
       node, freeze the start-up objects out of the garbage collector, spin in ``spin_once``
       steps until a stop signal arrived or the node set ``exit_requested``.
    3. Always: remove the node from the executor, destroy it (it saves its state), shut the
       executor and rclpy down, in that order, while the context is still valid, within
       :data:`SHUTDOWN_DEADLINE_S` (finalization included).
    """
    STOP.install()
    argv = list(sys.argv if args is None else args)
    try:
        with STOP.interruptible(node_class.NODE_NAME):
            check_params_files(argv)
            try:
                kind = executor_kind(getattr(node_class, 'EXECUTOR', None))
            except ValueError as exc:
                raise StartError(f'invalid setting: {exc}') from None
            prepare = getattr(node_class, 'prepare', None)
            if prepare is not None:
                prepare()
    except StartError as exc:
        _log(node_class, 'fatal', str(exc))
        return EXIT_START_FAILED
    if STOP.requested:          # arrived just after the interruptible part
        STOP.exit_now(node_class.NODE_NAME)
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:   # rcl's error for bad arguments
        _log(node_class, 'fatal', str(_init_error(exc)))
        return EXIT_START_FAILED
    executor = node = None
    try:
        executor = make_executor(kind)
        node = node_class()
        # A full garbage collection scans every object made at import and start-up (rclpy,
        # numpy, numba: 10-30 ms here), a stall that queues 10-30 samples at 1 kHz. Freezing
        # them keeps collections to the objects made while running.
        gc.collect()
        gc.freeze()
        executor.add_node(node)
        while not STOP.requested and not getattr(node, 'exit_requested', False):
            executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)
        return 0
    except ParameterError as exc:
        _log(node_class, 'fatal', f'invalid parameter: {exc}')
        return EXIT_START_FAILED
    finally:
        faulthandler.dump_traceback_later(SHUTDOWN_DEADLINE_S, exit=True)
        _teardown(executor, node)
        STOP.ignore_from_now()   # a late signal must not kill the finalizing interpreter


def _teardown(executor: Optional[Executor], node) -> None:
    # Node first, executor last: shutting the executor down first crashed the recorder
    # (SIGSEGV) now and then while it closed its bag.
    if executor is not None and node is not None:
        executor.remove_node(node)
    if node is not None:
        node.destroy_node()
    if executor is not None:
        executor.shutdown()
    rclpy.try_shutdown()
