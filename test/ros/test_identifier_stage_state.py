"""The identifier stage's state file: one unit, validated before saving, previous file kept."""

from lpv_ident.identification.config import IdentifierConfig, PAPER_RANGES
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.sample_codec import encode_sample
from lpv_ident.ros.stages import IdentifierStage
from lpv_ident.utils.atomic_file import previous_path
from lpv_ident.utils.state_archive import StateError
import pytest
from sample_rows import engine_like_rows, ROW_NAMES

ROWS = engine_like_rows(80, seed=6)


def feed(stage, ks, stream_id=5, rows=ROWS):
    outs = []
    for k in ks:
        names, positions = encode_sample(k, dict(zip(ROW_NAMES, rows[k])), stream_id=stream_id)
        outs.append(stage.process(names, positions, k * 20_000_000))
    return outs


def test_the_stream_lock_travels_in_the_same_file(tmp_path):
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    feed(stage, range(40))
    path = tmp_path / 'state.npz'
    stage.save(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ['state.npz']   # no side file
    restored = IdentifierStage.load(path)
    assert restored.guard.state() == stage.guard.state()
    outs = feed(restored, range(40, 80))
    assert all(o.accepted for o in outs) and outs[-1].model.k == 79


def test_a_core_only_state_re_primes_on_its_first_sample(tmp_path):
    # paper mode trains from the second sample of a stream on (product mode's prefilter
    # settles first), which makes the re-priming visible in the count
    config = IdentifierConfig(mode='paper', range_min=PAPER_RANGES[0],
                              range_max=PAPER_RANGES[1])
    rows = engine_like_rows(40, seed=6, config=config)
    ident = MLOSELM(config)
    for k in range(40):
        ident.step(k, rows[k, :2], rows[k, 2:3], rows[k, 3:])
    path = tmp_path / 'core.npz'
    ident.save(path)
    stage = IdentifierStage.load(path)
    outs = feed(stage, range(10), rows=rows)   # a new source from 0, after the core's k 39
    assert all(o.accepted for o in outs) and outs[0].new_stream
    assert stage.identifier.n_trained == ident.n_trained + 9


def test_a_state_that_could_not_be_loaded_is_not_saved(tmp_path):
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    feed(stage, range(40))
    path = tmp_path / 'state.npz'
    stage.save(path)
    good = path.read_bytes()
    stage.identifier.P[...] *= -1.0
    # the default estimator ('auto') may use instrumental variables, whose P is checked by its
    # diagonal (least squares': positive definite)
    with pytest.raises(StateError, match='not positive'):
        stage.save(path)
    assert path.read_bytes() == good


def test_restore_falls_back_to_the_previous_state_and_says_why(tmp_path):
    stage = IdentifierStage(MLOSELM(IdentifierConfig()))
    feed(stage, range(30))
    path = tmp_path / 'state.npz'
    stage.save(path)
    feed(stage, range(30, 40))
    stage.save(path)
    path.write_bytes(path.read_bytes()[:50])
    restored = IdentifierStage.restore(path)
    assert restored.path == previous_path(path) and 'damaged' in restored.refused
    assert restored.stage.guard.last_k == 29
    previous_path(path).write_bytes(b'')
    with pytest.raises(StateError, match='previous state is refused too'):
        IdentifierStage.restore(path)
