"""
The common front of the installed executables (the console scripts of setup.py).

Each function here first points numba's cache at a directory of the user's (never the install
tree) and, for the node executables, takes over SIGINT/SIGTERM (:mod:`stop_signals`), and only
then imports its tool: rclpy, numpy and numba take a second or more to import, and a Ctrl-C
in that second must end the process quietly (status 0, one line), not with a traceback. The tools
are named as strings, as setup.py names them; this module imports none of them itself.
"""

import importlib
import os
from pathlib import Path

from lpv_ident.utils.stop_signals import STOP

#: Environment variable of numba's cache directory (numba reads it when it is imported).
NUMBA_CACHE_ENV = 'NUMBA_CACHE_DIR'
#: Executables that run a ROS node (or the suite) and handle stop signals themselves.
NODE_TOOLS = {
    'engine_simulator': 'lpv_ident.ros.nodes.engine_simulator_node:main',
    'identifier': 'lpv_ident.ros.nodes.identifier_node:main',
    'predictor': 'lpv_ident.ros.nodes.predictor_node:main',
    'recorder': 'lpv_ident.ros.nodes.recorder_node:main',
    'mpc_controller': 'lpv_ident.ros.nodes.mpc_controller_node:main',
    'fleet_simulator': 'lpv_ident.ros.nodes.fleet_simulator_node:main',
    'fleet_identifier': 'lpv_ident.ros.nodes.fleet_identifier_node:main',
    'fleet_predictor': 'lpv_ident.ros.nodes.fleet_predictor_node:main',
    'run_pipeline': 'lpv_ident.ros.fleet_runner:main',
}
#: Offline tools: a Ctrl-C raises KeyboardInterrupt as in any Python program.
OFFLINE_TOOLS = {
    'replay_bag': 'lpv_ident.ros.fleet_replay:main',
    'recover_bag': 'lpv_ident.ros.bag_recovery:main',
    'identify_offline': 'lpv_ident.evaluation.offline:main',
    'evaluate': 'lpv_ident.evaluation.cli:main',
    'train_mpc_identifier': 'lpv_ident.ros.mpc_training:main',
}


def user_cache_dir() -> Path:
    """Return the numba cache directory used unless NUMBA_CACHE_DIR is set."""
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'lpv_ident' / 'numba'


def use_user_cache() -> None:
    """Set NUMBA_CACHE_DIR to :func:`user_cache_dir` unless the user has chosen one."""
    if not os.environ.get(NUMBA_CACHE_ENV):
        os.environ[NUMBA_CACHE_ENV] = str(user_cache_dir())


def start(name: str):
    """Run executable ``name``; return what its main returns (the exit status)."""
    use_user_cache()
    target = NODE_TOOLS.get(name) or OFFLINE_TOOLS[name]
    module_name, function = target.split(':')
    if name not in NODE_TOOLS:
        return getattr(importlib.import_module(module_name), function)()
    STOP.install()
    with STOP.interruptible(name):
        module = importlib.import_module(module_name)
    return getattr(module, function)()


def engine_simulator():
    """``ros2 run lpv_ident engine_simulator``."""
    return start('engine_simulator')


def identifier():
    """``ros2 run lpv_ident identifier``."""
    return start('identifier')


def predictor():
    """``ros2 run lpv_ident predictor``."""
    return start('predictor')


def recorder():
    """``ros2 run lpv_ident recorder``."""
    return start('recorder')


def mpc_controller():
    """``ros2 run lpv_ident mpc_controller``."""
    return start('mpc_controller')


def fleet_simulator():
    """``ros2 run lpv_ident fleet_simulator``."""
    return start('fleet_simulator')


def fleet_identifier():
    """``ros2 run lpv_ident fleet_identifier``."""
    return start('fleet_identifier')


def fleet_predictor():
    """``ros2 run lpv_ident fleet_predictor``."""
    return start('fleet_predictor')


def run_pipeline():
    """``ros2 run lpv_ident run_pipeline``."""
    return start('run_pipeline')


def replay_bag():
    """``ros2 run lpv_ident replay_bag``."""
    return start('replay_bag')


def recover_bag():
    """``ros2 run lpv_ident recover_bag``."""
    return start('recover_bag')


def identify_offline():
    """``identify_offline``."""
    return start('identify_offline')


def evaluate():
    """``evaluate``."""
    return start('evaluate')


def train_mpc_identifier():
    """``train_mpc_identifier``."""
    return start('train_mpc_identifier')
