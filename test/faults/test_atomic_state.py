"""
Fault injection, item 1: kill -9 during state saves never loses or breaks the state.

In place of the old in-place rewrite (a kill left a 0-byte file in 3 of 12 tries and the
node could not start again), the state is written atomically with the previous file kept.
"""

import json
from pathlib import Path
import random
import signal
import subprocess
import sys

from lpv_ident.ros import model_codec
from lpv_ident.ros.stages import IdentifierStage
from node_suite import sample_message, Suite
import pytest
from ros_helpers import engine_like_rows

pytestmark = pytest.mark.ros
HERE = Path(__file__).resolve().parent
SAVE_KILL_TRIES = 60


def test_kill_9_at_random_moments_of_a_save_never_loses_or_corrupts_the_state(tmp_path):
    # A lightweight writer process (fork, no ROS) killed 60 times mid-save on one file.
    result = subprocess.run([sys.executable, str(HERE / 'save_killer.py'), '--tries',
                             str(SAVE_KILL_TRIES), '--directory', str(tmp_path)],
                            capture_output=True, text=True, timeout=240)
    records = [json.loads(line) for line in result.stdout.splitlines()]
    summary = records.pop()
    assert summary['tries'] == SAVE_KILL_TRIES == len(records), result.stderr
    assert summary['unloadable'] == 0, [r for r in records if not r['loadable']]
    assert summary['corrupted'] == 0 and summary['older_than_last_save'] == 0, summary
    assert set(summary['lost_samples_per_try']) <= {0, 1}, summary
    # A kill leaves at most its own two temporaries (new content, fallback link); the next
    # save removes them, so they never pile up.
    assert summary['max_temporaries_left'] <= 2, summary
    assert result.returncode == 0, result.stdout + result.stderr


def test_identifier_node_killed_while_saving_every_sample_restarts_from_its_state(tmp_path):
    state = tmp_path / 'state.npz'
    args = ['-p', f'state_file:={state}', '-p', 'save_every:=1']
    rows = engine_like_rows(900, seed=31)
    rng = random.Random(5)
    s = Suite(tmp_path, identifier_args=args, start_predictor=False)
    try:
        s.wait_ready(1)
        k = 0
        for attempt in range(3):
            burst = rng.randint(60, 200)
            s.publish(sample_message(i, rows[i], stream_id=9) for i in range(k, k + burst))
            k += burst
            target = len(s.models) + rng.randint(20, burst - 20)
            s.probe.spin_until(lambda: len(s.models) >= target, what='models while saving')
            known = s.probe.subscriber_gids(s.sample_pub)
            s.identifier.process.send_signal(signal.SIGKILL)
            s.identifier.process.wait()
            s.identifier = s.start('identifier_node', args)
            s.probe.spin_until(lambda: 'restored' in s.identifier.output or not
                               s.identifier.alive(), what='the restarted identifier')
            assert s.identifier.alive(), s.identifier.output
            assert 'Traceback' not in s.identifier.output
            restored = IdentifierStage.restore(state).stage
            assert restored.guard.last_k is not None and restored.guard.last_k < k
            # The killed reader stays matched until its lease ends: wait for the new one.
            s.probe.wait_new_subscriber(s.sample_pub, known)
        # Samples that were published but not yet saved at a kill are gone (the sample stream
        # is volatile): the restored node accepts the jump forward and identifies the new
        # samples, up to the last.
        s.publish(sample_message(i, rows[i], stream_id=9) for i in range(k, k + 30))
        s.probe.spin_until(lambda: model_codec.decode_model(s.models[-1]).k == k + 29,
                           what='the model of the last sample after three kills')
        assert s.identifier.stop() == 0, s.identifier.output
    finally:
        s.close()
