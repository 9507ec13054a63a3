"""
Kill -9 recorder processes at random moments of a recording; recover each bag; check it.

A probe publishes numbered samples at a steady rate; ``tries`` recorder processes (mcap and
sqlite3 alternately) record them, each killed with SIGKILL at its own random moment. Every
bag is then rebuilt with ``recover_bag`` and read back with rosbags and, for mcap, with the
mcap library. A try passes when the recovered bag holds, in order and without a hole, every
sample published more than ``LATE_S`` before the kill.

Run alone: ``python test/faults/bag_killer.py --tries 20`` prints one line per try.
"""

import argparse
import json
import os
from pathlib import Path
import random
import signal
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE.parents[1])]

from lpv_ident.ros import bag, bag_recovery  # noqa: E402
from lpv_ident.ros.qos import SAMPLE_PUB_QOS  # noqa: E402
from lpv_ident.ros.sample_codec import encode_sample  # noqa: E402
from ros_helpers import NodeProcess, private_domain_id, Probe  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

JOINT_STATE = 'sensor_msgs/msg/JointState'
#: What the recorder may lose at a kill: the messages of the last second.
LATE_S = 1.0


def _mcap_library_count(path: Path) -> int:
    from mcap.reader import make_reader
    total = 0
    for storage in path.glob('*.mcap'):
        with open(storage, 'rb') as stream:
            total += sum(1 for _ in make_reader(stream).iter_messages())
    return total


def check_bag(path: Path, storage: str, sent, killed_at: float) -> dict:
    """Recover the bag of a killed recorder and compare it with what was published."""
    record = {'storage': storage, 'bag': path.name}
    try:
        report = bag_recovery.recover(path)
    except bag_recovery.RecoveryError as exc:
        record.update(recovered=False, error=str(exc))
        return record
    ks = [int(bag.deserialize(m.rawdata, JOINT_STATE).position[0])
          for m in bag.read_messages(path)]
    due = [k for k, t in sent if t < killed_at - LATE_S]
    before_kill = [k for k, t in sent if t < killed_at]
    record.update(recovered=True, units_kept=report.units_kept,
                  bytes_dropped=report.bytes_dropped, messages=len(ks),
                  in_order_without_hole=ks == list(range(len(ks))),
                  due=len(due), has_all_due=set(due) <= set(ks),
                  published_before_kill=len(before_kill),
                  lost_at_kill=len(before_kill) - len(ks),
                  # How long before the kill the oldest lost message was published.
                  oldest_lost_age_s=round(killed_at - sent[len(ks)][1], 3)
                  if len(ks) < len(before_kill) else 0.0)
    if storage == 'mcap':
        record['mcap_library_messages'] = _mcap_library_count(path)
    return record


def record_and_kill(directory: Path, tries: int, seed: int = 0, rate_hz: float = 200.0,
                    kill_window_s=(2.0, 5.0)):
    """Run ``tries`` recorders against one publisher, kill each at a random moment."""
    rng = random.Random(seed)
    domain = private_domain_id()
    probe = Probe(domain)
    recorders = []
    try:
        pub = probe.node.create_publisher(JointState, 'sample', SAMPLE_PUB_QOS)
        for i in range(tries):
            storage = ('mcap', 'sqlite3')[i % 2]
            path = directory / f'bag_{i}_{storage}'
            process = NodeProcess('recorder_node', domain, [
                '-p', f'bag_path:={path}', '-p', f'storage:={storage}',
                '-p', 'topics:=[sample]'])
            recorders.append({'path': path, 'storage': storage, 'process': process})
        probe.wait_subscribers(pub, tries, timeout=120)
        start = time.monotonic()
        for rec in recorders:
            rec['kill_at'] = start + rng.uniform(*kill_window_s)
        sent = []
        k = 0
        period = 1.0 / rate_hz
        while any('killed_at' not in rec for rec in recorders):
            now = time.monotonic()
            if now >= start + k * period:
                names, positions = encode_sample(k, {'ng_pct': 90.0, 'np_pct': 100.0})
                pub.publish(JointState(name=names, position=positions))
                sent.append((k, time.monotonic()))
                k += 1
            for rec in recorders:
                if 'killed_at' not in rec and now >= rec['kill_at']:
                    os.kill(rec['process'].process.pid, signal.SIGKILL)
                    rec['killed_at'] = time.monotonic()
            probe.executor.spin_once(timeout_sec=period / 4)
        for rec in recorders:
            rec['process'].process.wait()
    finally:
        for rec in recorders:
            rec['process'].close()
        probe.close()
    return [check_bag(rec['path'], rec['storage'], sent, rec['killed_at'])
            for rec in recorders]


def passed(record: dict) -> bool:
    """Return whether a try's bag was recovered with every sample older than LATE_S."""
    ok = record.get('recovered') and record['has_all_due'] and record['in_order_without_hole']
    if ok and record['storage'] == 'mcap':
        ok = record['mcap_library_messages'] == record['messages']
    return bool(ok)


def main(argv=None) -> int:
    """Command line: run the tries, print one JSON line per try and a summary line."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--tries', type=int, default=10)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='bag_killer_') as scratch:
        records = record_and_kill(Path(scratch), args.tries, args.seed)
    for record in records:
        print(json.dumps(record))
    good = sum(passed(r) for r in records)
    print(json.dumps({'tries': len(records), 'recovered_with_all_due': good,
                      'lost_at_kill': [r.get('lost_at_kill') for r in records]}))
    return 0 if good == len(records) else 1


if __name__ == '__main__':
    sys.exit(main())
