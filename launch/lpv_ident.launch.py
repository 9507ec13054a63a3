"""
The lpv_ident suite under ``ros2 launch``: simulator -> identifier -> predictor (-> recorder).

    ros2 launch lpv_ident lpv_ident.launch.py
    ros2 launch lpv_ident lpv_ident.launch.py namespace:=/engine1 altitude:=2000.0 noise:=true
    ros2 launch lpv_ident lpv_ident.launch.py speed_up:=5.0 bag:=bags/run1 use_sim_time:=true

The same suite as ``run_pipeline`` (which stays the plain-Python way to run it): the nodes take
the installed ``config/*.yaml`` and these arguments on top; the simulator starts its flight once
the identifier, the predictor (and the recorder) have subscribed, so that they get every sample.
With ``stop_at_end`` (the default) the launch ends DRAIN_S (1 s) after the flight is done, time
for the other nodes to take the last samples, models and forecasts; Ctrl-C stops every
node cleanly at any moment (status 0, the bag completed). ``ros2 launch lpv_ident
lpv_ident.launch.py --show-args`` lists the arguments.

``engines:=N`` (N > 1) starts a fleet instead (docs/fleet.md): ``fleet_identifier`` and
``fleet_predictor`` serving ``engine01`` ... ``engineNN`` (under ``namespace``), then
``fleet_simulator`` with each engine's own flight, as ``run_pipeline --engines N`` does with
one group::

    ros2 launch lpv_ident lpv_ident.launch.py engines:=8 duration:=30.0 speed_up:=1.0
"""

from pathlib import Path
import shutil
import tempfile

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction
from launch.actions import RegisterEventHandler, TimerAction
from launch.event_handlers import OnProcessExit, OnShutdown
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from lpv_ident.ros.fleet import FleetSpec, group_parameters, GroupSettings, MAX_ENGINES
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.validation import InputError
import yaml

#: Wall time (s) between the simulator's exit and the launch's shutdown (the last messages of
#: the flight still in the other nodes' queues are processed and recorded).
DRAIN_S = 1.0
#: name, default, description of every launch argument.
ARGUMENTS = (
    ('namespace', '', 'Namespace of the whole suite, e.g. /engine1 (empty: none).'),
    ('scenario', 'figure3', "Flight: 'figure3', 'fuel_steps' or a CSV/YAML profile path."),
    ('altitude', '0.0', 'Flight altitude, m (0-11000).'),
    ('noise', 'false', 'Measurement noise on the published signals: true or false.'),
    ('speed_up', '10.0', 'Simulated seconds per wall-clock second (> 0).'),
    ('duration', '0.0', 'Simulated seconds to fly (0: the whole scenario).'),
    ('horizon', '5', 'Forecast steps ahead of the predictor (integer >= 1).'),
    ('bag', '', 'Record the suite topics to this new bag directory (empty: no recording).'),
    ('storage', 'mcap', 'Storage plugin of the bag: mcap or sqlite3.'),
    ('use_sim_time', 'false', 'The simulator publishes /clock and the other nodes run on it.'),
    ('stop_at_end', 'true', 'End the launch when the flight is done: true or false.'),
    ('engines', '1', 'Engines: 1 runs the one-engine nodes; N > 1 (up to 999) runs N engines '
     '(engine01 ...) on the three fleet nodes, each with its own flight spread over the '
     'envelope (altitude 0) or at altitude (otherwise); no bag, no use_sim_time.'),
)


def _number(name: str, text: str, kind=float):
    try:
        return kind(text)
    except ValueError:
        words = 'an integer' if kind is int else 'a number'
        raise ValueError(f'launch argument {name}: expected {words}, got {text!r}') from None


def _flag(name: str, text: str) -> bool:
    lowered = text.strip().lower()
    if lowered not in ('true', 'false'):
        raise ValueError(f'launch argument {name}: expected true or false, got {text!r}')
    return lowered == 'true'


def _suite(context):
    """Build the nodes from the launch arguments (checked here, before any node starts)."""
    arg = {name: LaunchConfiguration(name).perform(context) for name, _, _ in ARGUMENTS}
    speed_up = _number('speed_up', arg['speed_up'])
    if not speed_up > 0:
        raise ValueError(f'launch argument speed_up: must be > 0, got {speed_up:g}')
    sim_time = _flag('use_sim_time', arg['use_sim_time'])
    recording = bool(arg['bag'])
    config = Path(get_package_share_directory('lpv_ident')) / 'config'
    namespace = arg['namespace']
    engines = _number('engines', arg['engines'], int)
    if not 1 <= engines <= MAX_ENGINES:
        raise ValueError(f'launch argument engines: must be in [1, {MAX_ENGINES}], got {engines}')
    if engines > 1:
        return _fleet(arg, engines, speed_up, config)

    def node(name: str, files, values: dict) -> Node:
        return Node(package='lpv_ident', executable=name, name=name, namespace=namespace,
                    output='screen', emulate_tty=False,
                    parameters=[str(config / f) for f in files] + [values])

    consumers = [
        node('identifier', ['identifier.yaml', 'identifier_node.yaml'],
             {'use_sim_time': sim_time}),
        node('predictor', ['predictor.yaml'],
             {'use_sim_time': sim_time, 'horizon': _number('horizon', arg['horizon'], int)}),
    ]
    if recording:
        consumers.append(node('recorder', ['recorder.yaml'], {
            'use_sim_time': sim_time, 'bag_path': str(Path(arg['bag']).resolve()),
            'storage': arg['storage'], 'sample_last': True}))
    simulator = node('engine_simulator', ['engine_simulator.yaml', 'engine_simulator_node.yaml'],
                     {'scenario': arg['scenario'], 'altitude_m': _number('altitude',
                                                                         arg['altitude']),
                      'noise': _flag('noise', arg['noise']), 'speed_up': speed_up,
                      'duration_s': _number('duration', arg['duration']),
                      'publish_clock': sim_time, 'wait_for_subscribers': len(consumers),
                      'exit_when_done': _flag('stop_at_end', arg['stop_at_end'])})
    actions = consumers + [simulator]
    if _flag('stop_at_end', arg['stop_at_end']):
        actions.append(_shutdown_after(simulator, 'the flight is done'))
    return actions


def _shutdown_after(simulator: Node, reason: str) -> RegisterEventHandler:
    """Shut the launch down DRAIN_S after the simulator exits (the rest take the last data)."""
    return RegisterEventHandler(OnProcessExit(
        target_action=simulator,
        on_exit=[TimerAction(period=DRAIN_S, actions=[EmitEvent(event=Shutdown(
            reason=reason))])]))


def _fleet(arg: dict, engines: int, speed_up: float, config: Path) -> list:
    """Build the fleet nodes of ``engines`` engines: consumers first, the simulator last."""
    for name, given in (('bag', bool(arg['bag'])),
                        ('use_sim_time', _flag('use_sim_time', arg['use_sim_time']))):
        if given:
            raise ValueError(f'launch argument {name}: needs engines:=1 (the fleet nodes have '
                             'no recorder and no /clock)')
    defaults = {'scenario': arg['scenario'], 'noise': _flag('noise', arg['noise'])}
    altitude = _number('altitude', arg['altitude'])
    if altitude != 0.0:
        defaults['altitude_m'] = altitude
    duration = _number('duration', arg['duration'])
    if duration:
        defaults['duration_s'] = duration
    stop_at_end = _flag('stop_at_end', arg['stop_at_end'])
    try:
        spec = FleetSpec.spread(engines, defaults)
    except InputError as exc:
        raise ValueError(f'launch arguments: {exc}') from None
    settings = GroupSettings(speed_up=speed_up, horizon=_number('horizon', arg['horizon'], int),
                             wait_for_subscribers=2, exit_when_done=stop_at_end)
    identifier = load_ros_parameters(config / 'identifier.yaml', 'identifier')
    params = group_parameters(spec, spec.namespaces, settings, identifier)
    # One plain params file (launch_ros would write the lists of a dict as Python tuples,
    # which no strict YAML reader takes), removed when the launch shuts down.
    workdir = Path(tempfile.mkdtemp(prefix='lpv_fleet_launch_'))
    params_file = workdir / 'fleet.yaml'
    params_file.write_text(yaml.safe_dump({f'/**/{role}': {'ros__parameters': values}
                                           for role, values in params.items()}),
                           encoding='utf-8')
    nodes = {role: Node(package='lpv_ident', executable=role, name=role,
                        namespace=arg['namespace'], output='screen', emulate_tty=False,
                        parameters=[str(params_file)])
             for role in params}
    simulator = nodes.pop('fleet_simulator')
    actions = list(nodes.values()) + [simulator, RegisterEventHandler(OnShutdown(
        on_shutdown=[OpaqueFunction(function=lambda _: shutil.rmtree(workdir, True))]))]
    if stop_at_end:
        actions.append(_shutdown_after(simulator, 'every flight is done'))
    return actions


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments; the nodes are made from their values at launch time."""
    declared = [DeclareLaunchArgument(name, default_value=default, description=description)
                for name, default, description in ARGUMENTS]
    return LaunchDescription(declared + [OpaqueFunction(function=_suite)])
