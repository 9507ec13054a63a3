"""
Two hosts, emulated by two Linux network namespaces joined by a veth pair.

Host A runs a Fast DDS discovery server and a fleet (run_pipeline --engines 2); host B runs a
remote consumer of the engines' models: with ROS_DISCOVERY_SERVER it gets every model of every
engine across the link, and a consumer on B without the server (simple discovery) finds nothing,
so the models reached B through the server's discovery. Needs root (ip netns); skipped without.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

import pytest
from ros_helpers import private_domain_id, REPO, ros_env, warm_core_cache

pytestmark = pytest.mark.ros
CONSUMER = REPO / 'test' / 'remote_consumer.py'


def discovery_server():
    """Return the wheels' Fast DDS discovery server and its library path, or None."""
    exe = Path(sys.prefix) / 'bin' / 'fast-discovery-server'
    site = next(Path(sys.prefix).glob('lib/python3*/site-packages'), None)
    libs = [str(Path(sys.prefix) / 'lib')]
    if site is not None:
        libs += [str(p) for p in site.glob('*.libs')]
    return (exe, os.pathsep.join(libs)) if exe.is_file() else None


def ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


@pytest.fixture
def hosts():
    """Namespaces A and B on 10.213.x.1 and .2, or skip when this user cannot make them."""
    tag = os.getpid() % 200
    names = (f'lpv_a{tag}', f'lpv_b{tag}')
    try:
        ip('netns', 'add', names[0])
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.skip(f'no network namespaces here ({exc})')
    try:
        ip('netns', 'add', names[1])
        ip('link', 'add', f'va{tag}', 'type', 'veth', 'peer', 'name', f'vb{tag}')
        addresses = (f'10.213.{tag}.1', f'10.213.{tag}.2')
        for name, dev, address in zip(names, (f'va{tag}', f'vb{tag}'), addresses):
            ip('link', 'set', dev, 'netns', name)
            ip('netns', 'exec', name, 'ip', 'addr', 'add', f'{address}/24', 'dev', dev)
            ip('netns', 'exec', name, 'ip', 'link', 'set', dev, 'up')
            ip('netns', 'exec', name, 'ip', 'link', 'set', 'lo', 'up')
        yield names, addresses
    finally:
        for name in names:
            ip('netns', 'del', name, check=False)


def test_a_remote_consumer_gets_every_model_through_the_discovery_server(hosts):
    server = discovery_server()
    if server is None:
        pytest.skip('no fast-discovery-server in this environment')
    warm_core_cache()
    (host_a, host_b), (address_a, _) = hosts
    domain = private_domain_id()
    env = dict(ros_env(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               ROS_DISCOVERY_SERVER=f'{address_a}:11811')
    plain = {k: v for k, v in env.items() if k != 'ROS_DISCOVERY_SERVER'}
    topics = '/engine01/model,/engine02/model'

    def on(host, cmd, environment, out):
        return subprocess.Popen(['ip', 'netns', 'exec', host, *cmd], cwd=str(REPO),
                                env=environment, stdout=out, stderr=subprocess.STDOUT)
    exe, libs = server
    procs = []
    try:
        procs.append(on(host_a, [str(exe), '-i', '0', '-l', address_a, '-p', '11811'],
                        dict(env, LD_LIBRARY_PATH=libs), subprocess.DEVNULL))
        remote = on(host_b, [sys.executable, str(CONSUMER), topics, '151', '90'], env,
                    subprocess.PIPE)
        alone = on(host_b, [sys.executable, str(CONSUMER), topics, '151', '12'], plain,
                   subprocess.PIPE)
        procs += [remote, alone]
        fleet = subprocess.run(
            ['ip', 'netns', 'exec', host_a, sys.executable, '-m', 'lpv_ident.ros.fleet_runner',
             '--engines', '2', '--duration', '3', '--speed-up', '3', '--no-latency', '--quiet'],
            cwd=str(REPO), env=env, capture_output=True, text=True, timeout=180)
        assert fleet.returncode == 0, fleet.stdout + fleet.stderr
        assert 'total (2)      302      302       302     0' in fleet.stdout
        got = json.loads(remote.communicate(timeout=120)[0].strip().splitlines()[-1])
        nothing = json.loads(alone.communicate(timeout=60)[0].strip().splitlines()[-1])
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert {t: sorted(ks) for t, ks in got.items()} == {
        t: list(range(151)) for t in topics.split(',')}
    assert nothing == {t: [] for t in topics.split(',')}
