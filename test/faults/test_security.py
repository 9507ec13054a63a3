"""
Item 9: security notes, SROS2 enclaves and the access control files shipped in security/.

SROS2 cannot be enforced on this machine (the Fast DDS wheel has no security libraries), so
this tests what can be: every node starts in its enclave with security off, and the policy
names exactly the topics and services each live node uses, no more and no less.
"""

from pathlib import Path
import xml.etree.ElementTree as ElementTree

from lpv_ident.ros.runner import ENCLAVE_ROOT, Monitor, MONITOR_ENCLAVE, NODES
import pytest
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from ros_helpers import NodeProcess, private_domain_id, Probe, REPO

SECURITY = REPO / 'security'
POLICY = SECURITY / 'lpv_ident.policy.xml'
#: Options that make each node use every topic its policy allows (clock, plotting signals).
NODE_ARGS = {
    'engine_simulator': ['--params-file', 'config/engine_simulator.yaml', '--params-file',
                         'config/engine_simulator_node.yaml', '-p', 'publish_clock:=true'],
    'identifier': ['-p', 'use_sim_time:=true'],
    'predictor': ['-p', 'use_sim_time:=true'],
    'recorder': ['-p', 'use_sim_time:=true'],
    'mpc_controller': ['--params-file', 'config/mpc_controller.yaml', '-p',
                       'use_sim_time:=true'],
}


def resolve(name: str, node: str, namespace: str = '/') -> str:
    """Resolve a policy expression (relative, absolute or ~ private) to a full name."""
    if name.startswith('~'):
        return f'{namespace.rstrip("/")}/{node}{name[1:]}'
    if name.startswith('/'):
        return name
    return f'{namespace.rstrip("/")}/{name}'


def policy_profiles():
    """Return {enclave: {node: {'publish': set, 'subscribe': set, 'reply': set}}}."""
    root = ElementTree.parse(POLICY).getroot()
    assert root.tag == 'policy' and root.get('version') == '0.2.0'
    enclaves = {}
    for enclave in root.find('enclaves'):
        profiles = {}
        for profile in enclave.find('profiles'):
            node, ns = profile.get('node'), profile.get('ns')
            rules = {'publish': set(), 'subscribe': set(), 'reply': set()}
            for group in profile:
                items = {resolve(item.text, node, ns) for item in group}
                for kind in rules:
                    if group.get(kind) == 'ALLOW':
                        rules[kind] |= items
            profiles[node] = rules
        enclaves[enclave.get('path')] = profiles
    return enclaves


def test_the_policy_has_one_enclave_per_node_and_one_for_the_single_process_runner():
    enclaves = policy_profiles()
    expected = {f'{ENCLAVE_ROOT}/{name}' for name in NODES} | {
        MONITOR_ENCLAVE, f'{ENCLAVE_ROOT}/run_pipeline'}
    assert set(enclaves) == expected
    for path, profiles in enclaves.items():
        if not path.endswith('run_pipeline'):
            assert list(profiles) == [path.rsplit('/', 1)[1]]
    single = enclaves[f'{ENCLAVE_ROOT}/run_pipeline']
    assert set(single) == {*NODES, 'suite_monitor'}


def test_the_governance_file_is_valid_and_closes_the_domain():
    root = ElementTree.parse(SECURITY / 'governance.xml').getroot()
    rule = root.find('domain_access_rules/domain_rule')
    assert rule.findtext('allow_unauthenticated_participants') == 'false'
    assert rule.findtext('enable_join_access_control') == 'true'
    topic = rule.find('topic_access_rules/topic_rule')
    assert topic.findtext('enable_read_access_control') == 'true'
    assert topic.findtext('enable_write_access_control') == 'true'
    assert topic.findtext('data_protection_kind') == 'ENCRYPT'


def graph_of(node, name: str, namespace: str = '/') -> dict:
    """Return what the live node ``name`` publishes, subscribes and serves (empty if absent)."""
    try:
        return {'publish': {t for t, _ in node.get_publisher_names_and_types_by_node(
                    name, namespace)},
                'subscribe': {t for t, _ in node.get_subscriber_names_and_types_by_node(
                    name, namespace)},
                'reply': {s for s, _ in node.get_service_names_and_types_by_node(
                    name, namespace)}}
    except _rclpy.NodeNameNonExistentError:   # not discovered (yet)
        return {}


@pytest.mark.ros
def test_every_node_starts_in_its_enclave_and_uses_exactly_what_its_policy_allows(tmp_path):
    enclaves = policy_profiles()
    domain = private_domain_id()
    probe = Probe(domain)
    processes = {}
    try:
        for name, args in NODE_ARGS.items():
            extra = ['-p', f'bag_path:={tmp_path / "bag"}'] if name == 'recorder' else []
            processes[name] = NodeProcess(f'{name}_node', domain, [
                *args, *extra, '--enclave', f'{ENCLAVE_ROOT}/{name}'])
        node = probe.node

        def complete():
            for name in NODE_ARGS:
                assert processes[name].alive(), processes[name].output
                want = enclaves[f'{ENCLAVE_ROOT}/{name}'][name]
                if graph_of(node, name) != want:
                    return False
            return True
        probe.spin_until(complete, timeout=90,
                         what='every node using what its policy names')
        for name in NODE_ARGS:
            assert processes[name].stop() == 0, processes[name].output
    finally:
        for process in processes.values():
            process.close()
        probe.close()


@pytest.mark.ros
def test_the_runner_monitor_uses_exactly_what_its_policy_allows():
    want = policy_profiles()[MONITOR_ENCLAVE]['suite_monitor']
    domain = private_domain_id()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain, args=['--ros-args', '--enclave',
                                                        MONITOR_ENCLAVE])
    probe = Probe(domain)
    monitor = Monitor(5, watch_np=True, context=context)
    try:
        probe.spin_until(lambda: graph_of(probe.node, 'suite_monitor') == want, timeout=30,
                         what='the monitor matching its policy')
    finally:
        monitor.destroy_node()
        rclpy.try_shutdown(context=context)
        probe.close()


def test_the_docs_say_how_the_suite_is_exposed_and_secured():
    security = (REPO / 'docs' / 'security.md').read_text()
    readme = (REPO / 'README.md').read_text()
    for needle in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'run_pipeline',
                   'ros2 run', 'ros2 launch', 'ros2 security', 'governance.xml',
                   'lpv_ident.policy.xml', '--enclave'):
        assert needle in security, needle
    for path in policy_profiles():
        assert path in security, path
    assert 'docs/security.md' in readme and 'ROS_AUTOMATIC_DISCOVERY_RANGE' in readme
    assert Path(SECURITY / 'governance.xml').is_file()
