"""
Replay a recorded bag through the identifier and predictor offline, as fast as the CPU allows.

The samples of the bag's sample topic are decoded (rosbags, no ROS needed) and handed, in bag
order, to the same :class:`~lpv_ident.ros.stages.IdentifierStage` and
:class:`~lpv_ident.ros.stages.PredictorStage` the nodes run. For the same configuration (or
restored state) and the same samples in the same order the models are bit-identical to the
live ones; :func:`compare_models` checks that against the bag's model topic.

Command line (``replay_bag``)::

    python -m lpv_ident.ros.replay BAG [--params-file config/identifier.yaml] [--state-file S]
        [--sample-topic /sample] [--model-topic /model] [--horizon 5]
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
from lpv_ident.ros.stages import ErrorStats, IdentifierStage, PredictorStage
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
    predictor = PredictorStage(horizon=horizon)
    result = ReplayResult(sample_topic=topic)
    stage.warm_up()
    start = time.perf_counter()
    decoder = SerializedSampleDecoder()   # the bytes as received, as the fleet nodes read them
    for message in bag.read_messages(path, topics=[topic]):
        out = stage.process_serialized(message.rawdata, decoder)
        result.n_samples += 1
        if not out.accepted:
            result.n_rejected += 1
            continue
        predictor.add_sample(out.sample)
        if out.model is not None:
            if keep_models:
                result.models[out.model.k] = encode_model(out.model)[1]
            # The predictor node sees the decoded message; decoding is exact (see model_codec).
            predictor.add_model(out.model)
    result.elapsed_s = time.perf_counter() - start
    result.n_forecasts = predictor.n_forecasts
    result.n_errors = predictor.n_errors
    result.errors = predictor.stats
    return result


def recorded_models(path, model_topic: Optional[str] = None) -> Dict[int, np.ndarray]:
    """Return ``{k: data}`` of the model messages in the bag (decoded and checked)."""
    topic = model_topic or find_topic(path, MULTI_ARRAY, 'model')
    models = {}
    decoder, reader = SerializedModelDecoder(), MultiArrayReader()   # straight from the bytes
    for message in bag.read_messages(path, topics=[topic]):
        models[decoder.decode(message.rawdata).k] = reader.read(message.rawdata)[1].copy()
    return models


def compare_models(replayed: Dict[int, np.ndarray], recorded: Dict[int, np.ndarray]) -> dict:
    """Count models identical bit for bit, different, and present on one side only."""
    common = sorted(set(replayed) & set(recorded))
    different = [k for k in common if replayed[k].tobytes() != recorded[k].tobytes()]
    return {'compared': len(common), 'identical': len(common) - len(different),
            'different': different, 'only_replayed': sorted(set(replayed) - set(recorded)),
            'only_recorded': sorted(set(recorded) - set(replayed))}


def make_stage(params_file: Optional[str], state_file: Optional[str]) -> IdentifierStage:
    """Build the identifier stage from a restored state, or from a params file / defaults."""
    if state_file:
        return IdentifierStage.load(state_file)
    config = IdentifierConfig.from_yaml(params_file) if params_file else IdentifierConfig()
    return IdentifierStage(MLOSELM(config))


def main(argv=None) -> int:
    """Command line: replay a bag, print throughput, errors and the model comparison."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('bag', help='rosbag2 directory (mcap or sqlite3)')
    parser.add_argument('--params-file', default=str(Path('config') / 'identifier.yaml'),
                        help='identifier parameters (those of the live run)')
    parser.add_argument('--state-file', default='',
                        help='start from this saved identifier state instead')
    parser.add_argument('--sample-topic', default=None)
    parser.add_argument('--model-topic', default=None)
    parser.add_argument('--horizon', type=int, default=5)
    args = parser.parse_args(argv)
    try:
        stage = make_stage(args.params_file, args.state_file)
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
    except InputError as exc:
        print(f'no recorded models to compare with: {exc}')
        return 0
    cmp = compare_models(result.models, recorded)
    print(f'models compared with the bag: {cmp["identical"]}/{cmp["compared"]} bit-identical, '
          f'{len(cmp["only_recorded"])} only in the bag, {len(cmp["only_replayed"])} only '
          'replayed')
    return 0 if not cmp['different'] else 1


if __name__ == '__main__':
    sys.exit(main())
