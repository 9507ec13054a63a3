"""
The identifier (+ predictor) suite of the node tests: real node processes fed by a probe.

``Suite`` starts the identifier (and predictor) as processes on a private domain with a probe
that publishes samples and collects models, forecasts, errors and diagnostics;
``sample_message`` builds a sample message, ``offline_run`` the core's reference models.
"""

from diagnostic_msgs.msg import DiagnosticArray
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.prediction import predict, relative_error_pct
from lpv_ident.identification.state_observer import StateObserver
from lpv_ident.ros.node_main import EXECUTOR_ENV
from lpv_ident.ros.qos import MODEL_SUB_QOS, SAMPLE_PUB_QOS, STREAM_QOS
from lpv_ident.ros.sample_codec import encode_sample
import numpy as np
from ros_helpers import NodeProcess, private_domain_id, Probe, ROW_NAMES
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

HORIZON = 5


def sample_message(k, row, stream_id=None, stamp_ns=None):
    """Build the JointState of sample k from an engine_like_rows row."""
    names, positions = encode_sample(k, dict(zip(ROW_NAMES, row)), stream_id=stream_id)
    msg = JointState(name=names, position=positions)
    ns = k * 20_000_000 if stamp_ns is None else stamp_ns
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return msg


def offline_run(rows, k0=0, start_state='filtered'):
    """
    Run the core on rows: models per k, and the k+p forecast errors per origin k.

    Forecasts start where the predictor's ``start_state`` says: the state observer run over
    the models in order (the default), or the measured state.
    """
    ident = MLOSELM(IdentifierConfig())
    models = {}
    for i, row in enumerate(rows):
        k = k0 + i
        result = ident.step(k, row[:2], row[2:3], row[3:], t_s=k * 0.02)
        if result.model is not None:
            models[k] = result.model
    errors = {}
    observer, last = StateObserver(2, 1, 2), None
    for k, model in sorted(models.items()):
        i = k - k0
        x0, offset = rows[i, :2], None
        if start_state == 'filtered':
            x0 = observer.update(model.to_physical(), x0, rows[i, 2:3], rows[i, 3:],
                                 restart=last != k - 1)
            offset, last = observer.disturbance, k
        if i + HORIZON < len(rows):
            fc = predict(model, x0, HORIZON, u0=rows[i, 2:3], output_offset=offset)
            actual = np.r_[rows[i + HORIZON, :2], rows[i + HORIZON, 3:]]
            errors[k] = relative_error_pct(fc.y[HORIZON], actual)
    return models, errors


class Suite:
    """Identifier + predictor processes and a probe that publishes samples and collects."""

    def __init__(self, tmp_path, identifier_args=(), start_predictor=True, namespace='',
                 executor=None, predictor_args=()):
        self.domain = private_domain_id()
        self.env = {EXECUTOR_ENV: executor} if executor else {}
        self.tmp_path = tmp_path
        self.processes = []
        self.remap = ['-r', f'__ns:={namespace}'] if namespace else []
        self.probe = Probe(self.domain, namespace=namespace)
        node = self.probe.node
        self.sample_pub = node.create_publisher(JointState, 'sample', SAMPLE_PUB_QOS)
        self.models = self.probe.collect(Float64MultiArray, 'model', MODEL_SUB_QOS)
        self.forecasts = self.probe.collect(JointTrajectory, 'forecast', STREAM_QOS)
        self.errors = self.probe.collect(JointState, 'forecast_error', STREAM_QOS)
        self.diagnostics = self.probe.collect(DiagnosticArray, 'diagnostics', 10)
        self.identifier = self.start('identifier_node', list(identifier_args) + self.remap)
        self.predictor = (self.start('predictor_node', list(predictor_args) + self.remap)
                          if start_predictor else None)

    def start(self, module, ros_args=()):
        process = NodeProcess(module, self.domain, ros_args, env=self.env)
        self.processes.append(process)
        return process

    def wait_ready(self, n_sample_subscribers):
        self.probe.wait_subscribers(self.sample_pub, n_sample_subscribers)
        self.probe.wait_matched('model')
        if self.predictor is not None:
            self.probe.wait_matched('forecast')
            self.probe.wait_matched('forecast_error')

    def publish(self, messages):
        for msg in messages:
            self.sample_pub.publish(msg)
            self.probe.executor.spin_once(timeout_sec=0.001)

    def diagnostics_of(self, node_name):
        """Return the latest diagnostics key/values of ``node_name``."""
        for array in reversed(self.diagnostics):
            status = array.status[0]
            if status.name.endswith(node_name):
                return {kv.key: kv.value for kv in status.values}
        return None

    def close(self):
        for process in self.processes:
            process.close()
        self.probe.close()
