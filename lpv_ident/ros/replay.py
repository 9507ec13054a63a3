"""
Replay a recorded bag through the identifier and predictor offline, as fast as the CPU allows.

The samples of the bag's sample topic are decoded (rosbags, no ROS needed) and handed, in bag
order, to the same :class:`~lpv_ident.ros.stages.IdentifierStage` and
:class:`~lpv_ident.ros.stages.PredictorStage` the nodes run. For the same configuration (or
restored state) and the same samples in the same order the models are bit-identical to the
live ones; :func:`compare_models` checks that against the bag's model topic.

Command line (``replay_bag``)::

    python -m lpv_ident.ros.replay BAG [--params-file config/identifier.yaml] [--state-file S]
        [--node-params-file config/identifier_node.yaml] [--sample-topic /sample]
        [--model-topic /model] [--horizon 5]

Exit status: 0 when at least one model was compared and every compared model is
bit-identical (and none is only in the bag); 1 when it compared nothing or found a
difference (a recorded model that does not decode counts as one); 2 when the bag or the
state file is damaged or missing (one line says which).
"""

import argparse
from dataclasses import dataclass, field
from pathlib import Path
import sys
import time
from typing import Dict, Optional

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros import bag
from lpv_ident.ros.cdr import MultiArrayReader
from lpv_ident.ros.model_codec import encode_model, SerializedModelDecoder
from lpv_ident.ros.sample_serialized import SerializedSampleDecoder
from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.ros.stages import ErrorStats, IdentifierStage, PredictorStage
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.validation import InputError
import numpy as np

JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'


@dataclass
class ReplayResult:
    """Outcome of a replay: model data per k, counts, forecast error statistics, time taken."""

    sample_topic: str
    models: Dict[int, np.ndarray] = field(default_factory=dict)
    n_samples: int = 0
    n_rejected: int = 0
    n_forecasts: int = 0
    n_errors: int = 0
    errors: Optional[ErrorStats] = None
    elapsed_s: float = 0.0


def find_topic(path, msgtype: str, suffix: str) -> str:
    """Return the bag's only topic of ``msgtype`` whose name ends with ``suffix``."""
    found = [t for t, kind in bag.bag_topics(path).items()
             if kind == msgtype and t.rsplit('/', 1)[-1] == suffix]
    if len(found) != 1:
        raise InputError(f'bag {path} needs exactly one {msgtype} topic named .../{suffix}, '
                         f'found {found}; name it explicitly')
    return found[0]


def replay(path, stage: IdentifierStage, horizon: int = 5,
           sample_topic: Optional[str] = None, keep_models: bool = True) -> ReplayResult:
    """
    Run ``stage`` (and a predictor of ``horizon``) over the samples of the bag at ``path``.

    ``keep_models`` keeps every model's message data (``result.models``), to compare with the
    recorded ones; without it the models are not encoded at all.
    """
    topic = sample_topic or find_topic(path, JOINT_STATE, 'sample')
    predictor = PredictorStage(horizon=horizon, guard=stage.guard.settings)
    result = ReplayResult(sample_topic=topic)
    stage.warm_up()
    start = time.perf_counter()
    decoder = SerializedSampleDecoder()   # the bytes as received, as the fleet nodes read them
    for message in bag.read_messages(path, topics=[topic]):
        out = stage.process_serialized(message.rawdata, decoder)
        if out.reason == 'malformed':   # bytes that are no JointState: the bag is broken
            raise bag.BagError(f'bag {path}: a {topic} message does not decode as '
                               f'{JOINT_STATE} ({out.detail})')
        result.n_samples += 1
        for item in (*out.released, out):
            if not item.accepted:
                continue
            predictor.add_sample(item.sample)
            if item.model is not None:
                if keep_models:
                    result.models[item.model.k] = encode_model(item.model)[1]
                # The predictor node sees the decoded message; decoding is exact (model_codec).
                predictor.add_model(item.model)
    result.elapsed_s = time.perf_counter() - start
    result.n_rejected = sum(stage.rejected.values())
    result.n_forecasts = predictor.n_forecasts
    result.n_errors = predictor.n_errors
    result.errors = predictor.stats
    return result


class RecordedModels(dict):
    """``{k: data}`` of a bag's models; ``undecodable`` counts those that did not decode."""

    undecodable: int = 0


def recorded_models(path, model_topic: Optional[str] = None) -> RecordedModels:
    """Return ``{k: data}`` of the model messages in the bag (decoded and checked)."""
    topic = model_topic or find_topic(path, MULTI_ARRAY, 'model')
    models = RecordedModels()
    decoder, reader = SerializedModelDecoder(), MultiArrayReader()   # straight from the bytes
    for message in bag.read_messages(path, topics=[topic]):
        try:
            models[decoder.decode(message.rawdata).k] = reader.read(message.rawdata)[1].copy()
        except (InputError, ValueError, IndexError, TypeError, KeyError, UnicodeDecodeError):
            models.undecodable += 1
    return models


def compare_models(replayed: Dict[int, np.ndarray], recorded: Dict[int, np.ndarray]) -> dict:
    """Count models identical bit for bit, different, and present on one side only."""
    common = sorted(set(replayed) & set(recorded))
    different = [k for k in common if replayed[k].tobytes() != recorded[k].tobytes()]
    return {'compared': len(common), 'identical': len(common) - len(different),
            'different': different, 'only_replayed': sorted(set(replayed) - set(recorded)),
            'only_recorded': sorted(set(recorded) - set(replayed)),
            'undecodable': getattr(recorded, 'undecodable', 0)}


def guard_settings(node_params_file: Optional[str]) -> GuardSettings:
    """Read the identifier node's sequence guard bounds from its params file (or defaults)."""
    if not node_params_file or not Path(node_params_file).is_file():
        return GuardSettings()
    params = load_ros_parameters(node_params_file, 'identifier')
    defaults = GuardSettings()
    stamp_s = params.get('max_stamp_jump_s', defaults.max_stamp_jump_ns * 1e-9)
    return GuardSettings(max_index_jump=params.get('max_index_jump', defaults.max_index_jump),
                         max_stamp_jump_ns=max(1, int(round(float(stamp_s) * 1e9))),
                         resync_samples=params.get('resync_samples', defaults.resync_samples))


def make_stage(params_file: Optional[str], state_file: Optional[str],
               guard: Optional[GuardSettings] = None) -> IdentifierStage:
    """Build the identifier stage from a restored state, or from a params file / defaults."""
    if state_file:
        return IdentifierStage.load(state_file, guard)
    config = IdentifierConfig.from_yaml(params_file) if params_file else IdentifierConfig()
    return IdentifierStage(MLOSELM(config), guard=guard)


def add_stage_options(parser: argparse.ArgumentParser) -> None:
    """Add the options every replay takes: the identifier's parameters and the horizon."""
    parser.add_argument('--params-file', default=str(Path('config') / 'identifier.yaml'),
                        help='identifier parameters (those of the live run)')
    parser.add_argument('--node-params-file',
                        default=str(Path('config') / 'identifier_node.yaml'),
                        help='identifier node parameters: the sequence guard bounds')
    parser.add_argument('--horizon', type=int, default=5)


def main(argv=None) -> int:
    """Command line: replay a bag, print throughput, errors and the model comparison."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('bag', help='rosbag2 directory (mcap or sqlite3)')
    add_stage_options(parser)
    parser.add_argument('--state-file', default='',
                        help='start from this saved identifier state instead')
    parser.add_argument('--sample-topic', default=None)
    parser.add_argument('--model-topic', default=None)
    args = parser.parse_args(argv)
    try:
        guard = guard_settings(args.node_params_file)
        stage = make_stage(args.params_file, args.state_file, guard)
        # Models up to the restored state's last sample predate the replay: not compared.
        restored_k = stage.guard.last_k if args.state_file else None
        result = replay(args.bag, stage, args.horizon, args.sample_topic)
    except (InputError, OSError) as exc:
        print(f'replay_bag: {exc}', file=sys.stderr)
        return 2
    rate = result.n_samples / result.elapsed_s if result.elapsed_s > 0 else float('inf')
    print(f'replayed {result.n_samples} samples from {result.sample_topic} in '
          f'{result.elapsed_s:.3f} s ({rate:,.0f} samples/s): {len(result.models)} models, '
          f'{result.n_rejected} rejected, {result.n_forecasts} forecasts, '
          f'{result.n_errors} scored')
    if result.errors is not None:
        print(f'k+{args.horizon} forecast error (relative, %):')
        print(result.errors.table())
    try:
        recorded = recorded_models(args.bag, args.model_topic)
    except bag.BagError as exc:
        print(f'replay_bag: {exc}', file=sys.stderr)
        return 2
    except InputError as exc:
        print(f'no recorded models to compare with: {exc}; nothing was compared')
        return 1
    if restored_k is not None:
        for k in [k for k in recorded if k <= restored_k]:
            del recorded[k]
    cmp = compare_models(result.models, recorded)
    print(f'models compared with the bag: {cmp["identical"]}/{cmp["compared"]} bit-identical, '
          f'{len(cmp["different"])} different, {cmp["undecodable"]} undecodable, '
          f'{len(cmp["only_recorded"])} only in the bag, {len(cmp["only_replayed"])} only '
          'replayed')
    if not cmp['compared']:
        print('nothing was compared')
        return 1
    if cmp['different'] or cmp['undecodable'] or cmp['only_recorded']:
        shown = cmp['different'][:5] or cmp['only_recorded'][:5]
        print(f'DIFFERENCE: the replay does not reproduce the recorded models (k {shown} ...)')
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
