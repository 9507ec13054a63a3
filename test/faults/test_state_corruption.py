"""
Fault injection, item 4: corrupt state files are refused with one line and exit 2.

Each kind of damage is applied to a good state file. Files altered behind the checksum's back
(the checksum recomputed, as a buggy or hostile writer would) test the validation itself:
shapes, dtypes, finiteness, P symmetric positive definite, integer counters, the config.
"""

import io
import json
from pathlib import Path
import subprocess
import sys
import zipfile

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.stages import IdentifierStage
from lpv_ident.utils.atomic_file import previous_path
from lpv_ident.utils.state_archive import encode_state, read_state, StateError
from node_suite import sample_message, Suite
import numpy as np
import pytest
from ros_helpers import engine_like_rows, NodeProcess, private_domain_id, REPO

ROWS = engine_like_rows(300, seed=13)


@pytest.fixture(scope='module')
def good_state(tmp_path_factory):
    """
    Return a state saved by a stage after 300 samples: its bytes and (meta, arrays).

    Least squares, whose covariances the loader checks for symmetry and positive
    definiteness (instrumental variables' are not symmetric: see the 'auto' test below).
    """
    stage = IdentifierStage(MLOSELM(IdentifierConfig(estimator='ls')))
    for k, row in enumerate(ROWS):
        msg = sample_message(k, row, stream_id=2)
        stage.process(msg.name, msg.position, k * 20_000_000)
    path = tmp_path_factory.mktemp('good') / 'state.npz'
    stage.save(path)
    return path.read_bytes(), read_state(path)


def rewritten(change):
    """Return a corruption that edits (meta, arrays) and recomputes the checksum."""
    def corrupt(data, state):
        meta, arrays = json.loads(json.dumps(state[0])), {k: v.copy() for k, v in
                                                          state[1].items()}
        change(meta, arrays)
        meta.pop('sha256', None)
        meta.pop('arrays', None)
        return encode_state(meta, arrays)
    return corrupt


def _p_block(meta, arrays):
    n_out = len(meta['config']['state_names']) + len(meta['config']['output_names'])
    return arrays['weights'][:, n_out:]


def _negate_p(meta, arrays):
    _p_block(meta, arrays)[...] *= -1.0


def _skew_p(meta, arrays):
    _p_block(meta, arrays)[0, -1] += 1.0


def _huge_header(data, state):
    """Give the weights a .npy header that claims 298 GiB (200000 x 200000 float64)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {'descr': '<f8', 'fortran_order': False,
                                                  'shape': (200_000, 200_000)})
    buffer = io.BytesIO(data)
    out = io.BytesIO()
    with zipfile.ZipFile(buffer) as source, zipfile.ZipFile(out, 'w') as target:
        for info in source.infolist():
            payload = source.read(info)
            if info.filename == 'weights.npy':
                payload = header.getvalue() + b'\0' * 64
            target.writestr(info.filename, payload)
    return out.getvalue()


def _pickled(data, state):
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(data)) as source, zipfile.ZipFile(out, 'w') as target:
        for info in source.infolist():
            payload = source.read(info)
            if info.filename == 'memory.npy':
                arr = io.BytesIO()
                np.save(arr, np.array([{'a': 1}], dtype=object), allow_pickle=True)
                payload = arr.getvalue()
            target.writestr(info.filename, payload)
    return out.getvalue()


def _flip(data, state):
    middle = bytearray(data)
    middle[len(middle) // 2] ^= 0x40
    return bytes(middle)


CORRUPTIONS = {
    'empty file': (lambda data, state: b'', 'damaged'),
    'truncated to half': (lambda data, state: data[:len(data) // 2], 'damaged'),
    'random bytes': (lambda data, state: np.random.default_rng(1).bytes(len(data)),
                     'damaged'),
    'one flipped byte': (_flip, 'damaged|checksum|header'),
    'trailing garbage': (lambda data, state: data + b'garbage' * 10, 'damaged|checksum'),
    'array broadcast from a scalar': (
        rewritten(lambda m, a: a.update(weights=np.array(0.5))), "'weights'"),
    'inf in the weights': (rewritten(lambda m, a: a['weights'].__setitem__((0, 0), np.inf)),
                           'non-finite'),
    'NaN in the memory': (rewritten(lambda m, a: a['memory'].__setitem__(0, np.nan)),
                          'non-finite'),
    'P not positive definite': (rewritten(_negate_p), 'positive definite'),
    'P not symmetric': (rewritten(_skew_p), 'not symmetric'),
    'output covariance not positive definite': (
        rewritten(lambda m, a: a['p_output'].__imul__(-1.0)), 'p_output is not positive'),
    'output covariance not symmetric': (
        rewritten(lambda m, a: a['p_output'].__setitem__((0, -1), a['p_output'][0, -1] + 1.0)),
        'p_output is not symmetric'),
    'last_k = 1999.5': (rewritten(lambda m, a: m.update(last_k=1999.5)), 'last_k'),
    'negative counter': (rewritten(lambda m, a: m['counters'].update(updates=-3)),
                         "counter 'updates'"),
    'fractional counter': (rewritten(lambda m, a: m['counters'].update(samples=7.5)),
                           "counter 'samples'"),
    'invalid config': (rewritten(lambda m, a: m['config'].update(range_min=[1.0])),
                       'invalid configuration'),
    'config of 10^6 hidden nodes': (
        rewritten(lambda m, a: m['config'].update(hidden_per_group=[10**6, 1, 1])),
        'expected|cannot be built'),
    'float32 weights': (rewritten(lambda m, a: a.update(weights=a['weights'].astype(
        np.float32))), "'weights'"),
    'missing array': (rewritten(lambda m, a: a.pop('memory')), 'arrays'),
    'unexpected array': (rewritten(lambda m, a: a.update(extra=np.zeros(3))), 'arrays'),
    'older format': (rewritten(lambda m, a: m.update(format=1)), 'format'),
    'bad stream bookkeeping': (rewritten(lambda m, a: m['stream'].update(k_offset='x')),
                               'stream bookkeeping'),
    'header claiming 298 GiB': (_huge_header, 'header says'),
    'pickled object array': (_pickled, 'Python objects'),
}


@pytest.mark.parametrize('kind', sorted(CORRUPTIONS))
def test_a_corrupt_state_is_refused_with_one_clear_line(good_state, tmp_path, kind):
    corrupt, match = CORRUPTIONS[kind]
    path = tmp_path / 'state.npz'
    path.write_bytes(corrupt(*good_state))
    with pytest.raises(StateError, match=match) as err:
        IdentifierStage.load(path)
    message = str(err.value)
    assert '\n' not in message and str(path) in message
    if kind != 'bad stream bookkeeping':   # the core's own loader reads no stream part
        with pytest.raises(StateError):
            MLOSELM.load(path)


def test_an_auto_estimator_state_with_a_negative_covariance_diagonal_is_refused(tmp_path):
    # the shipped estimator: instrumental variables once noisy data has been trained on
    config = IdentifierConfig(auto_iv_after=100)
    stage = IdentifierStage(MLOSELM(config))
    rng = np.random.default_rng(4)
    for k, row in enumerate(ROWS):
        noisy = np.asarray(row, dtype=float) * (1.0 + 0.002 * rng.uniform(-1.0, 1.0, len(row)))
        msg = sample_message(k, noisy, stream_id=2)
        stage.process(msg.name, msg.position, k * 20_000_000)
    assert stage.identifier.noise_pct > config.prefilter_noise_pct
    p_mat = stage.identifier.P
    assert np.max(np.abs(p_mat - p_mat.T)) > 1e-6 * np.max(np.abs(p_mat))   # iv has run
    path = tmp_path / 'state.npz'
    stage.save(path)
    assert IdentifierStage.load(path).guard.last_k == len(ROWS) - 1
    path.write_bytes(rewritten(_negate_p)(path.read_bytes(), read_state(path)))
    with pytest.raises(StateError, match='P has a diagonal entry that is not positive'):
        IdentifierStage.load(path)


def test_the_good_state_and_its_rewritten_copy_load(good_state, tmp_path):
    path = tmp_path / 'state.npz'
    path.write_bytes(rewritten(lambda m, a: None)(*good_state))
    assert IdentifierStage.load(path).guard.last_k == len(ROWS) - 1


@pytest.mark.ros
@pytest.mark.parametrize('kind', ['truncated to half', 'NaN in the memory',
                                  'P not positive definite', 'header claiming 298 GiB'])
def test_the_identifier_node_refuses_a_corrupt_state_in_one_line_with_status_2(
        good_state, tmp_path, kind):
    path = tmp_path / 'state.npz'
    path.write_bytes(CORRUPTIONS[kind][0](*good_state))
    proc = NodeProcess('identifier_node', private_domain_id(), ['-p', f'state_file:={path}'])
    try:
        assert proc.wait(timeout=60) == 2, proc.output
        out = proc.output
        lines = [line for line in out.splitlines() if str(path) in line]
        assert len(lines) == 1 and 'cannot restore' in lines[0], out
        assert 'Traceback' not in out
    finally:
        proc.close()


@pytest.mark.ros
def test_the_identifier_node_falls_back_to_the_previous_state_and_says_so(
        good_state, tmp_path):
    path = tmp_path / 'state.npz'
    previous_path(path).write_bytes(good_state[0])
    path.write_bytes(good_state[0][:100])
    s = Suite(tmp_path, identifier_args=['-p', f'state_file:={path}'], start_predictor=False)
    try:
        s.probe.spin_until(lambda: 'restored' in s.identifier.output or not s.identifier.alive(),
                           what='the identifier restoring')
        out = s.identifier.output
        assert 'state refused' in out and 'restored the previous state' in out, out
        assert s.identifier.alive(), out
        # It continues the previous state's model sequence.
        s.wait_ready(1)
        s.publish(sample_message(k, ROWS[k % len(ROWS)], stream_id=2)
                  for k in range(len(ROWS), len(ROWS) + 10))
        s.probe.spin_until(lambda: len(s.models) >= 11, what='restored model + 10 new')
    finally:
        s.close()


def test_replay_bag_refuses_a_corrupt_state_file_in_one_line(good_state, tmp_path):
    path = tmp_path / 'state.npz'
    path.write_bytes(CORRUPTIONS['P not positive definite'][0](*good_state))
    result = subprocess.run([sys.executable, '-m', 'lpv_ident.ros.replay', str(tmp_path),
                             '--state-file', str(path)], cwd=str(REPO), capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2
    assert result.stderr.count('\n') == 1 and 'positive definite' in result.stderr
    assert Path(path).read_bytes()   # untouched
