"""
Replay a recorded bag through the identifier and predictor offline, as fast as the CPU allows.

The samples of the bag's sample topic are decoded (rosbags, no ROS needed) and handed, in bag
order, to the same :class:`~lpv_ident.ros.stages.IdentifierStage` and
:class:`~lpv_ident.ros.stages.PredictorStage` the nodes run. For the same configuration (or
restored state) and the same samples in the same order the models are bit-identical to the
live ones; :func:`compare_models` checks that against the bag's model topic. With the live
predictor's parameters (``--predictor-params-file``, its ``horizon``, ``window``,
``start_state`` and observer settings) the forecast errors are bit-identical too, and
:func:`compare_models` checks them too, against the bag's ``forecast_error`` topic when it
was recorded (:func:`recorded_forecast_errors`).

Command line (``replay_bag``)::

    python -m lpv_ident.ros.replay BAG [--params-file config/identifier.yaml] [--state-file S]
        [--node-params-file config/identifier_node.yaml] [--sample-topic /sample]
        [--model-topic /model] [--predictor-params-file config/predictor.yaml]
        [--horizon P] [--start-state filtered|measured] [--error-topic /forecast_error]

Exit status: 0 when at least one model was compared and every compared model is
bit-identical (and none is only in the bag), and so is every recorded forecast error the
replay made too; 1 when it compared nothing or found a difference (a recorded model that does
not decode counts as one); 2 when the bag, the state file or a params file is damaged or
missing (one line says which).
"""

import argparse
from dataclasses import dataclass, field
from pathlib import Path
import sys
import time
from typing import Dict, Optional

from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.identification.state_observer import START_STATES
from lpv_ident.ros import bag
from lpv_ident.ros.cdr import MultiArrayReader
from lpv_ident.ros.model_codec import encode_model, SerializedModelDecoder
from lpv_ident.ros.sample_codec import SAMPLE_INDEX
from lpv_ident.ros.sample_serialized import SerializedSampleDecoder
from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.ros.stages import ErrorStats, IdentifierStage, PredictorStage, stage_arguments
from lpv_ident.utils.params_file import load_ros_parameters
from lpv_ident.utils.resources import config_dir
from lpv_ident.utils.validation import InputError
import numpy as np

JOINT_STATE = 'sensor_msgs/msg/JointState'
MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'


@dataclass
class ReplayResult:
    """Outcome of a replay: model data per k, counts, forecast error statistics, time taken."""

    sample_topic: str
    models: Dict[int, np.ndarray] = field(default_factory=dict)
    #: ``{k: [horizon, error % of every output]}`` of each scored forecast (with the models).
    forecast_errors: Dict[int, np.ndarray] = field(default_factory=dict)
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
           sample_topic: Optional[str] = None, keep_models: bool = True,
           predictor: Optional[PredictorStage] = None) -> ReplayResult:
    """
    Run ``stage`` and ``predictor`` over the samples of the bag at ``path``.

    ``predictor`` defaults to a :class:`PredictorStage` of ``horizon`` with the predictor
    node's defaults (:func:`predictor_stage` builds one from a params file). ``keep_models``
    keeps every model's message data (``result.models``) and every forecast error
    (``result.forecast_errors``), to compare with the recorded ones; without it the models are
    not encoded at all.
    """
    topic = sample_topic or find_topic(path, JOINT_STATE, 'sample')
    if predictor is None:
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
            errors = predictor.add_sample(item.sample)[1]
            if item.model is not None:
                if keep_models:
                    result.models[item.model.k] = encode_model(item.model)[1]
                # The predictor node sees the decoded message; decoding is exact (model_codec).
                errors += predictor.add_model(item.model)[1]
            if keep_models:
                for error in errors:
                    # what the node's forecast_error message carries after sample_index
                    result.forecast_errors[error.k] = np.array([float(error.horizon),
                                                                *error.error_pct])
    result.elapsed_s = time.perf_counter() - start
    result.n_rejected = sum(stage.rejected.values())
    result.n_forecasts = predictor.n_forecasts
    result.n_errors = predictor.n_errors
    result.errors = predictor.stats
    return result


class RecordedMessages(dict):
    """
    ``{k: data}`` of one bag topic's messages (models, forecast errors) by sample index.

    ``undecodable`` counts the messages that did not decode.
    """

    undecodable: int = 0

    def drop_through(self, k: Optional[int]) -> None:
        """Forget the messages of sample indices up to ``k`` (none when ``k`` is None)."""
        if k is not None:
            for key in [key for key in self if key <= k]:
                del self[key]


def recorded_models(path, model_topic: Optional[str] = None) -> RecordedMessages:
    """Return ``{k: data}`` of the model messages in the bag (decoded and checked)."""
    topic = model_topic or find_topic(path, MULTI_ARRAY, 'model')
    models = RecordedMessages()
    decoder, reader = SerializedModelDecoder(), MultiArrayReader()   # straight from the bytes
    for message in bag.read_messages(path, topics=[topic]):
        try:
            models[decoder.decode(message.rawdata).k] = reader.read(message.rawdata)[1].copy()
        except (InputError, ValueError, IndexError, TypeError, KeyError, UnicodeDecodeError):
            models.undecodable += 1
    return models


def recorded_forecast_errors(path, error_topic: Optional[str] = None) -> RecordedMessages:
    """
    Return ``{k: [horizon, error % ...]}`` of the bag's forecast error messages.

    ``{}`` when the bag has no forecast error topic (and none was named). A message whose
    first two fields are not ``sample_index`` and ``horizon`` counts as undecodable.
    """
    if error_topic is None:
        found = [t for t, kind in bag.bag_topics(path).items()
                 if kind == JOINT_STATE and t.rsplit('/', 1)[-1] == 'forecast_error']
        if len(found) != 1:
            return RecordedMessages()
        error_topic = found[0]
    errors = RecordedMessages()
    for message in bag.read_messages(path, topics=[error_topic]):
        try:
            msg = bag.deserialize(message.rawdata, JOINT_STATE)
            if list(msg.name[:2]) != [SAMPLE_INDEX, 'horizon']:
                raise ValueError(f'fields {list(msg.name[:2])}')
            values = np.asarray(msg.position, dtype=float)
            errors[int(values[0])] = values[1:].copy()
        except (ValueError, IndexError, TypeError):
            errors.undecodable += 1
    return errors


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


def predictor_stage(params_file: Optional[str], guard: GuardSettings,
                    horizon: Optional[int] = None, start_state: Optional[str] = None
                    ) -> PredictorStage:
    """
    Build the predictor stage as the predictor node does from its params file (or defaults).

    ``horizon`` and ``start_state``, when given, override the file's values. The sequence
    guard is the identifier's (the replay feeds the predictor the samples it accepted).
    """
    params = {}
    if params_file:
        if not Path(params_file).is_file():
            raise InputError(f'predictor params file {params_file} does not exist')
        params = load_ros_parameters(params_file, 'predictor')
    settings = stage_arguments(params)
    if horizon is not None:
        settings['horizon'] = horizon
    if start_state is not None:
        settings['start_state'] = start_state
    return PredictorStage(guard=guard, **settings)


def make_stage(params_file: Optional[str], state_file: Optional[str],
               guard: Optional[GuardSettings] = None) -> IdentifierStage:
    """Build the identifier stage from a restored state, or from a params file / defaults."""
    if state_file:
        return IdentifierStage.load(state_file, guard)
    config = IdentifierConfig.from_yaml(params_file) if params_file else IdentifierConfig()
    return IdentifierStage(MLOSELM(config), guard=guard)


def add_stage_options(parser: argparse.ArgumentParser) -> None:
    """Add the options every replay takes: the identifier's and the predictor's parameters."""
    config = config_dir()   # the source tree's, else the installed package's
    parser.add_argument('--params-file', default=str(config / 'identifier.yaml'),
                        help='identifier parameters (those of the live run; default: the '
                             "package's config/identifier.yaml)")
    parser.add_argument('--node-params-file',
                        default=str(config / 'identifier_node.yaml'),
                        help='identifier node parameters: the sequence guard bounds')
    parser.add_argument('--horizon', type=int, default=None,
                        help="forecast steps (default: the predictor params file's, else 5)")
    default_predictor = config / 'predictor.yaml'
    parser.add_argument('--predictor-params-file',
                        default=str(default_predictor) if default_predictor.is_file() else '',
                        help='predictor node parameters (those of the live run): horizon, '
                             'window, start_state, observer settings')
    parser.add_argument('--start-state', choices=START_STATES, default=None,
                        help="the forecasts' start (default: the predictor params file's)")


def main(argv=None) -> int:
    """Command line: replay a bag, print throughput, errors and the model comparison."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('bag', help='rosbag2 directory (mcap or sqlite3)')
    add_stage_options(parser)
    parser.add_argument('--state-file', default='',
                        help='start from this saved identifier state instead')
    parser.add_argument('--sample-topic', default=None)
    parser.add_argument('--model-topic', default=None)
    parser.add_argument('--error-topic', default=None,
                        help="recorded forecast errors (default: the bag's .../forecast_error)")
    args = parser.parse_args(argv)
    try:
        guard = guard_settings(args.node_params_file)
        stage = make_stage(args.params_file, args.state_file, guard)
        predictor = predictor_stage(args.predictor_params_file, stage.guard.settings,
                                    args.horizon, args.start_state)
        # Models up to the restored state's last sample predate the replay: not compared.
        restored_k = stage.guard.last_k if args.state_file else None
        result = replay(args.bag, stage, predictor.horizon, args.sample_topic,
                        predictor=predictor)
    except (InputError, OSError) as exc:
        print(f'replay_bag: {exc}', file=sys.stderr)
        return 2
    rate = result.n_samples / result.elapsed_s if result.elapsed_s > 0 else float('inf')
    print(f'replayed {result.n_samples} samples from {result.sample_topic} in '
          f'{result.elapsed_s:.3f} s ({rate:,.0f} samples/s): {len(result.models)} models, '
          f'{result.n_rejected} rejected, {result.n_forecasts} forecasts, '
          f'{result.n_errors} scored')
    if result.errors is not None:
        print(f'k+{predictor.horizon} forecast error (relative, %), start state '
              f'{predictor.start_state}:')
        print(result.errors.table())
    try:
        recorded = recorded_models(args.bag, args.model_topic)
    except bag.BagError as exc:
        print(f'replay_bag: {exc}', file=sys.stderr)
        return 2
    except InputError as exc:
        print(f'no recorded models to compare with: {exc}; nothing was compared')
        return 1
    recorded.drop_through(restored_k)
    cmp = compare_models(result.models, recorded)
    print(f'models compared with the bag: {cmp["identical"]}/{cmp["compared"]} bit-identical, '
          f'{len(cmp["different"])} different, {cmp["undecodable"]} undecodable, '
          f'{len(cmp["only_recorded"])} only in the bag, {len(cmp["only_replayed"])} only '
          'replayed')
    if not cmp['compared']:
        print('nothing was compared')
        return 1
    status = 0
    if cmp['different'] or cmp['undecodable'] or cmp['only_recorded']:
        shown = cmp['different'][:5] or cmp['only_recorded'][:5]
        print(f'DIFFERENCE: the replay does not reproduce the recorded models (k {shown} ...)')
        status = 1
    try:
        recorded_errors = recorded_forecast_errors(args.bag, args.error_topic)
    except bag.BagError as exc:
        print(f'replay_bag: {exc}', file=sys.stderr)
        return 2
    recorded_errors.drop_through(restored_k)
    if not recorded_errors and not recorded_errors.undecodable:
        print('no recorded forecast errors to compare with')
        return status
    # A recording may start or stop mid-run: errors only one side has are counted, not faults.
    errors = compare_models(result.forecast_errors, recorded_errors)
    print(f'forecast errors compared with the bag: {errors["identical"]}/{errors["compared"]} '
          f'bit-identical, {len(errors["different"])} different, {errors["undecodable"]} '
          f'undecodable, {len(errors["only_recorded"])} only in the bag, '
          f'{len(errors["only_replayed"])} only replayed')
    if errors['different'] or errors['undecodable'] or not errors['compared']:
        print('DIFFERENCE: the replay does not reproduce the recorded forecast errors (k '
              f'{errors["different"][:5]} ...); were the predictor parameters those of the '
              'live run?')
        status = 1
    return status


if __name__ == '__main__':
    sys.exit(main())
