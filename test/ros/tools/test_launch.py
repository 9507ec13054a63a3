"""``ros2 launch lpv_ident lpv_ident.launch.py``: the suite, Ctrl-C at any moment, a fleet."""

import signal
import time

from diagnostic_msgs.msg import DiagnosticArray
from installed import clean_output
from lpv_ident.ros import bag
from lpv_ident.ros.model_codec import decode_model
from lpv_ident.ros.qos import MODEL_SUB_QOS, STREAM_SUB_QOS
import numpy as np
import pytest
from ros_helpers import Probe
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
import yaml

pytestmark = pytest.mark.ros
LAUNCH = ('ros2', 'launch', 'lpv_ident', 'lpv_ident.launch.py')
PROCESSES = ('identifier-1', 'predictor-2', 'recorder-3', 'engine_simulator-4')


def bag_counts(path) -> dict:
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']}


def recorder_count(arrays, topic: str) -> str:
    """Return the recorder's latest stored-message count of ``topic`` ('0' before any)."""
    for array in reversed(arrays):
        for status in array.status:
            if status.name.endswith('recorder'):
                values = {kv.key: kv.value for kv in status.values}
                return values.get(f'count.{topic}', '0')
    return '0'


def assert_every_process_finished_cleanly(output: str) -> None:
    for process in PROCESSES:
        assert f'[INFO] [{process}]: process has finished cleanly' in output, output
    assert clean_output(output) == [], output


def test_the_launch_file_runs_the_suite_to_the_end_and_records_it(ros, tmp_path):
    job = ros.start(*LAUNCH, 'namespace:=/engine1', 'duration:=3.0', 'speed_up:=10.0',
                    'altitude:=1000.0', 'noise:=true', 'use_sim_time:=true',
                    f'bag:={tmp_path / "bag"}')
    assert job.wait(timeout=180) == 0, job.output
    assert_every_process_finished_cleanly(job.output)
    counts = bag_counts(tmp_path / 'bag')
    # Product mode (the default) gives a model from the first sample on.
    assert counts['/engine1/sample'] == 151 and counts['/engine1/model'] == 151, counts
    assert counts['/engine1/forecast'] == 151 and counts['/engine1/forecast_error'] == 146
    # A prior error for every trained pair: product mode trains once its prefilter and
    # instruments have history, then on every sample to the end of the flight.
    priors = [int(bag.deserialize(m.rawdata, 'sensor_msgs/msg/JointState').position[0])
              for m in bag.read_messages(tmp_path / 'bag', ['/engine1/prior_error'])]
    assert len(priors) == counts['/engine1/prior_error'] > 50, counts
    assert priors == list(range(151 - len(priors), 151)), priors
    samples = [bag.deserialize(m.rawdata, 'sensor_msgs/msg/JointState')
               for m in bag.read_messages(tmp_path / 'bag', ['/engine1/sample'])]
    assert {dict(zip(s.name, s.position))['altitude_m'] for s in samples} == {1000.0}
    # Diagnostics carry the time base of the data: simulated seconds from 0, like the samples.
    stamps = [d.header.stamp.sec + 1e-9 * d.header.stamp.nanosec
              for d in (bag.deserialize(m.rawdata, 'diagnostic_msgs/msg/DiagnosticArray')
                        for m in bag.read_messages(tmp_path / 'bag', ['/engine1/diagnostics']))]
    assert stamps and all(0.0 <= t <= 3.0 for t in stamps), stamps


@pytest.mark.parametrize('moment', ['starting', 'flying'])
def test_ctrl_c_stops_the_launched_suite_cleanly(ros, tmp_path, moment):
    probe = Probe(ros.domain_id)
    try:
        # Not a sample subscriber: the simulator waits for exactly the suite's three.
        forecasts = probe.collect(JointTrajectory, 'forecast', STREAM_SUB_QOS)
        diagnostics = probe.collect(DiagnosticArray, 'diagnostics', 50)
        job = ros.start(*LAUNCH, 'speed_up:=2.0', f'bag:={tmp_path / "bag"}', tty=True)
        if moment == 'starting':
            # every node process is up and still importing and compiling (the first launch
            # on a cold CI machine takes longer than a fixed delay to start them)
            deadline = time.monotonic() + 60
            while job.output.count('process started with pid') < len(PROCESSES):
                assert time.monotonic() < deadline and job.alive(), job.output
                time.sleep(0.05)
            time.sleep(0.5)
        else:
            # Flying, and the recorder (which takes the samples on its own, and was seen once
            # 10 samples behind the predictor) says it has stored 100 samples.
            probe.spin_until(lambda: len(forecasts) >= 110, timeout=90, what='110 forecasts')
            probe.spin_until(lambda: int(recorder_count(diagnostics, '/sample')) >= 100,
                             timeout=60, what='the recorder storing 100 samples')
        job.send(signal.SIGINT)                  # Ctrl-C in the launching terminal
        assert job.wait(timeout=60) == 0, job.output
        assert_every_process_finished_cleanly(job.output)
        if moment == 'flying':
            assert bag_counts(tmp_path / 'bag')['/sample'] >= 100
    finally:
        probe.close()


def test_a_bad_launch_argument_is_named_before_any_node_starts(ros):
    result = ros.start(*LAUNCH, 'speed_up:=fast')
    assert result.wait(timeout=60) != 0
    assert "launch argument speed_up: expected a number, got 'fast'" in result.output
    assert 'process started' not in result.output


def test_engines_2_launches_a_fleet_whose_two_engines_both_get_their_models(ros):
    probe = Probe(ros.domain_id)
    try:
        # Transient local: the models reach this probe whenever it matches the publishers.
        # stop_at_end:=false keeps the nodes up until this probe has them all (seen once on
        # a loaded CI machine: a 0.2 s flight ended, and the launch with it, before the probe
        # had discovered the identifier, so its models were gone with the process).
        models = {e: probe.collect(Float64MultiArray, f'{e}/model', MODEL_SUB_QOS)
                  for e in ('engine01', 'engine02')}
        job = ros.start(*LAUNCH, 'engines:=2', 'duration:=2.0', 'speed_up:=10.0',
                        'stop_at_end:=false', tty=True)
        # 2 s of flight: samples k = 0..100, a model of each.
        try:
            probe.spin_until(lambda: all(len(m) >= 101 for m in models.values()), timeout=120,
                             what='101 models of each engine')
        except AssertionError as exc:
            raise AssertionError(f'{exc}: got {[len(m) for m in models.values()]}\n'
                                 f'{job.output}') from None
        job.send(signal.SIGINT)                  # Ctrl-C in the launching terminal
        assert job.wait(timeout=60) == 0, job.output
        for process in ('fleet_identifier-1', 'fleet_predictor-2', 'fleet_simulator-3'):
            assert f'[INFO] [{process}]: process has finished cleanly' in job.output, job.output
        assert clean_output(job.output) == [], job.output
        decoded = {e: [decode_model(m) for m in ms] for e, ms in models.items()}
        for engine_models in decoded.values():
            assert [m.k for m in engine_models] == list(range(101))
        # Each engine flew its own flight (the spread): their models differ.
        assert not np.array_equal(decoded['engine01'][-1].A, decoded['engine02'][-1].A)
    finally:
        probe.close()


def test_a_fleet_launch_refuses_what_the_fleet_nodes_cannot_do(ros, tmp_path):
    result = ros.start(*LAUNCH, 'engines:=2', f'bag:={tmp_path / "bag"}')
    assert result.wait(timeout=60) != 0
    assert 'launch argument bag: needs engines:=1' in result.output
    assert 'process started' not in result.output
