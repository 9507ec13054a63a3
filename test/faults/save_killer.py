"""
Kill -9 an identifier at random moments of its state saves, again and again; check what survives.

Each try forks a writer process that restores the state file (as a restarted identifier
node does), then identifies the next samples of one fixed flight and saves after every sample
(``save_every: 1``), reporting each completed save on a pipe. The harness sends SIGKILL at a
random moment (the writer spends nearly all its time saving, so the kill lands inside a save:
in the temp file write, the fsync, the fallback link or the rename) and then checks:

- the state file restores (:meth:`IdentifierStage.restore`: one line and exit 2 otherwise);
- it holds the last completed save or the one in flight, never anything older;
- its arrays and counters equal bit for bit those of an uninterrupted reference run over the
  same samples (no corruption, no sample trained twice or skipped);
- no temporary file piles up.

What a try loses is the samples processed since the last completed save (0 or 1 here).

Run alone: ``python test/faults/save_killer.py --tries 200`` prints the figures.
"""

import argparse
import json
import os
from pathlib import Path
import random
import select
import signal
import sys
import tempfile
import time

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE.parents[1])]

from lpv_ident.identification.config import IdentifierConfig  # noqa: E402
from lpv_ident.identification.mlos_elm import MLOSELM  # noqa: E402
from lpv_ident.ros.sample_codec import encode_sample  # noqa: E402
from lpv_ident.ros.stages import IdentifierStage  # noqa: E402
from lpv_ident.utils.atomic_file import previous_path  # noqa: E402
from sample_rows import engine_like_rows, ROW_NAMES  # noqa: E402

PERIOD_NS = 20_000_000


def flight(n: int):
    """Return the (names, positions, stamp) of ``n`` samples of one stream."""
    rows = engine_like_rows(n, seed=17)
    return [(*encode_sample(k, dict(zip(ROW_NAMES, row)), stream_id=4), k * PERIOD_NS)
            for k, row in enumerate(rows)]


def reference_states(samples):
    """Return {last k: (arrays, counters)} of an uninterrupted run saving after each sample."""
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    states = {}
    for k, (names, positions, stamp) in enumerate(samples):
        stage.process(names, positions, stamp)
        meta, arrays = stage.identifier.state()
        states[k] = (arrays, meta['counters'])
    return states


def _writer(path: Path, samples, report_fd: int) -> None:
    """Child: restore, then identify and save one sample after the other until killed."""
    if path.exists() or previous_path(path).exists():
        stage = IdentifierStage.restore(path).stage
    else:
        stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    start = 0 if stage.guard.last_k is None else stage.guard.last_k + 1
    os.write(report_fd, b'ready\n')
    for names, positions, stamp in samples[start:]:
        stage.process(names, positions, stamp)
        stage.save(path)
        os.write(report_fd, f'{stage.guard.last_k}\n'.encode())
    os.write(report_fd, b'end\n')
    time.sleep(60)


def _read_lines(fd: int, until_ready: bool, timeout_s: float = 30.0):
    lines, buffer = [], b''
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05 if until_ready else 0.0)
        if not ready:
            if until_ready:
                continue
            break
        chunk = os.read(fd, 65536)
        if not chunk:
            break
        buffer += chunk
        *done, buffer = buffer.split(b'\n')
        lines += [line.decode() for line in done]
        if until_ready and 'ready' in lines:
            break
    return lines


def kill_tries(tries: int, directory: Path, seed: int = 0, max_delay_s: float = 0.025):
    """Run ``tries`` kill -9 tries on one state file; return one record per try."""
    rng = random.Random(seed)
    samples = flight(tries * 40 + 100)
    reference = reference_states(samples)
    path = directory / 'identifier_state.npz'
    records = []
    ever_saved = False
    for attempt in range(tries):
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:   # the writer
            os.close(read_fd)
            try:
                _writer(path, samples, write_fd)
            finally:
                os._exit(0)
        os.close(write_fd)
        _read_lines(read_fd, until_ready=True)
        time.sleep(rng.uniform(0.0, max_delay_s))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        saved = [int(line) for line in _read_lines(read_fd, until_ready=False)
                 if line.lstrip('-').isdigit()]
        os.close(read_fd)
        ever_saved = ever_saved or bool(saved)
        records.append(check_state(path, saved, reference, attempt, ever_saved))
    return records


def check_state(path: Path, saved, reference, attempt: int, ever_saved: bool) -> dict:
    """Restore the state a kill left and compare it with the reference run."""
    record = {'try': attempt, 'saves_completed': len(saved),
              'last_reported_k': saved[-1] if saved else None}
    if not ever_saved and not path.exists() and not previous_path(path).exists():
        # Killed before the very first save completed: there was never a state to lose.
        record.update(loadable=True, nothing_saved_yet=True, restored_k=None,
                      from_fallback=False, identical_to_reference=True,
                      not_older_than_last_save=True, lost_samples=0,
                      temporaries=len(list(path.parent.glob(f'.{path.name}.tmp-*'))))
        return record
    try:
        restored = IdentifierStage.restore(path)
    except Exception as exc:  # noqa: B902 any failure to restore is what this test counts
        record.update(loadable=False, error=f'{type(exc).__name__}: {exc}')
        return record
    stage = restored.stage
    last_k = stage.guard.last_k
    meta, arrays = stage.identifier.state()
    want_arrays, want_counters = reference[last_k]
    identical = (meta['counters'] == want_counters and all(
        arrays[name].tobytes() == want_arrays[name].tobytes() for name in want_arrays))
    reported = record['last_reported_k']
    # Killed after the rename but before the report: one save newer than reported.
    current = reported is None or last_k in (reported, reported + 1)
    temporaries = sorted(p.name for p in path.parent.glob(f'.{path.name}.tmp-*'))
    record.update(loadable=True, restored_k=last_k, from_fallback=bool(restored.refused),
                  identical_to_reference=identical, not_older_than_last_save=current,
                  lost_samples=0 if reported is None else max(0, reported + 1 - last_k),
                  temporaries=len(temporaries))
    return record


def summarize(records) -> dict:
    """Add up the tries."""
    return {'tries': len(records),
            'unloadable': sum(not r['loadable'] for r in records),
            'corrupted': sum(r['loadable'] and not r['identical_to_reference'] for r in records),
            'older_than_last_save': sum(r['loadable'] and not r['not_older_than_last_save']
                                        for r in records),
            'restored_from_fallback': sum(r.get('from_fallback', False) for r in records),
            'max_temporaries_left': max((r.get('temporaries', 0) for r in records), default=0),
            'killed_before_any_save': sum(r.get('nothing_saved_yet', False) for r in records),
            'lost_samples_per_try': sorted({r.get('lost_samples', 0) for r in records}),
            'saves_per_try_median': sorted(r['saves_completed'] for r in records)[
                len(records) // 2]}


def main(argv=None) -> int:
    """Command line: run the tries, print one JSON record per try and the summary."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--tries', type=int, default=60)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--directory', default='')
    parser.add_argument('--quiet', action='store_true', help='print the summary only')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='save_killer_') as scratch:
        records = kill_tries(args.tries, Path(args.directory or scratch), args.seed)
    if not args.quiet:
        for record in records:
            print(json.dumps(record))
    summary = summarize(records)
    print(json.dumps(summary))
    bad = summary['unloadable'] + summary['corrupted'] + summary['older_than_last_save']
    return 0 if bad == 0 else 1


if __name__ == '__main__':
    sys.exit(main())
