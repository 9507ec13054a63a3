"""
One engine's share of a multi-engine node, as plain rclpy-free objects: bytes in, bytes out.

A multi-engine node holds one of these per engine namespace and only moves their bytes between
its raw subscriptions and publishers (:mod:`lpv_ident.ros.cdr`), so the per-message work is the
stages' own plus a few byte joins. Every engine has its own stage, decoders, writers, counters
and state file: nothing one engine receives or fails on reaches another.

- :class:`EngineSource`: an :class:`~lpv_ident.engine.simulator.EngineSimulator` and its
  stream, serialized samples out.
- :class:`EngineIdentifier`: serialized samples in, :class:`~lpv_ident.ros.stages.\
IdentifierStage`, serialized models and a-priori errors out; its own state file.
- :class:`EnginePredictor`: serialized samples and models in,
  :class:`~lpv_ident.ros.stages.PredictorStage`, serialized forecasts and realized errors out.
"""

from dataclasses import replace
import os
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from lpv_ident.engine.simulator import (EngineSimulator, SIGNALS, SimulationError,
                                        SimulatorConfig)
from lpv_ident.identification.config import IdentifierConfig
from lpv_ident.identification.mlos_elm import MLOSELM
from lpv_ident.ros.cdr import JointStateWriter, MultiArrayWriter, TrajectoryWriter
from lpv_ident.ros.model_codec import encode_model, SerializedModelDecoder
from lpv_ident.ros.node_status import IdentifierStatus, PredictorStatus, Status, WARN
from lpv_ident.ros.sample_codec import SAMPLE_INDEX, SampleError, seconds_to_ns
from lpv_ident.ros.sample_serialized import SerializedSampleDecoder, SerializedSampleEncoder
from lpv_ident.ros.sequence_guard import GuardSettings
from lpv_ident.ros.stages import IdentifierStage, PredictorStage
from lpv_ident.utils.atomic_file import previous_path
from lpv_ident.utils.validation import InputError
import numpy as np

#: Channels of a sample besides the five engine signals (as the one-engine simulator sends).
EXTRA = ('altitude_m', 'speed_mps', 'load_kw')
#: Suffix of a state file that could not be restored: kept beside, never overwritten.
UNREADABLE = '.unreadable'


class Failures:
    """Unexpected errors of one engine's callbacks: counted and kept, never passed on."""

    def __init__(self):
        self.count = 0
        self.last = ''

    def record(self, exc: BaseException) -> None:
        """Account one failure."""
        self.count += 1
        self.last = f'{type(exc).__name__}: {exc}'

    def values(self) -> Dict[str, str]:
        """Diagnostics entries (none while nothing failed)."""
        return {'internal_errors': str(self.count), 'last_internal_error': self.last} if (
            self.count) else {}


def new_stream_id() -> int:
    """Draw a stream id (31 bits, from the OS): a new one tells consumers of a restart."""
    return int.from_bytes(os.urandom(4), 'little') & 0x7FFFFFFF


class EngineSource:
    """
    One simulated engine: the samples it has published and the ones it owes by now.

    ``phase`` (a fraction of a sample period) staggers the engines of one simulator, so that
    their samples do not all leave in the same instant.
    """

    def __init__(self, namespace: str, config: SimulatorConfig, phase: float = 0.0,
                 stream_id: Optional[int] = None):
        self.namespace = namespace
        self.config = config
        self.sim = EngineSimulator(config)   # InputError for a bad configuration
        duration = config.duration_s or (self.sim.scenario.end_s - self.sim.t_s)
        self.n_total = int(round(duration / config.sample_period_s)) + 1
        self.phase = float(phase)
        self.stream_id = new_stream_id() if stream_id is None else int(stream_id)
        self.encoder = SerializedSampleEncoder(SIGNALS + EXTRA, self.stream_id)
        self.n_published = 0
        self.done = False
        self.last_error = ''
        self.failures = Failures()
        self._values = np.empty(len(SIGNALS) + len(EXTRA))

    def due(self, elapsed_samples: float) -> int:
        """Return the samples owed after ``elapsed_samples`` sample periods of (scaled) time."""
        return min(self.n_total, 1 + int(max(0.0, elapsed_samples - self.phase)))

    def next_sample(self) -> Optional[Tuple[bytes, np.ndarray]]:
        """
        Return the next sample as bytes and its signal values, or None when done.

        The first call returns the trimmed start (k = 0). A simulator failure ends this engine
        only (``last_error`` says why).
        """
        if self.done:
            return None
        try:
            sample = self.sim.current if self.n_published == 0 else self.sim.step()
        except SimulationError as exc:
            self.last_error = f'simulation stopped: {exc}'
            self.done = True
            return None
        values = self._values
        measured = sample.measured
        for i, name in enumerate(SIGNALS):
            values[i] = getattr(measured, name)
        for i, name in enumerate(EXTRA, start=len(SIGNALS)):
            values[i] = getattr(sample, name)
        try:
            raw = self.encoder.encode(sample.k, seconds_to_ns(sample.t_s), values)
        except SampleError as exc:
            self.last_error = f'simulation stopped: {exc}'
            self.done = True
            return None
        self.n_published += 1
        self.done = self.n_published >= self.n_total
        return raw, values

    def diagnostics(self, waiting: bool) -> Status:
        """Return ``(level, message, values)`` as the one-engine simulator reports them."""
        sim = self.sim
        values = {'samples_published': self.n_published, 'samples_total': self.n_total,
                  'k': sim.k, 't_s': f'{sim.t_s:.3f}', 'mode': sim.mode,
                  'stream_id': self.stream_id,
                  'events': '; '.join(f'{e.kind}@{e.t_s:.2f}s' for e in sim.events[-5:]),
                  'altitude_m': f'{self.config.altitude_m:g}', 'seed': self.config.seed,
                  'last_error': self.last_error}
        values.update(self.failures.values())
        level = WARN if (sim.events or self.last_error or self.failures.count) else 0
        message = 'waiting for sample subscribers' if waiting else (
            'done' if self.done else 'running')
        return level, message, {key: str(value) for key, value in values.items()}


class EngineIdentifier:
    """
    One engine's identifier: its own stage, decoder, writers and state file.

    The state file is the one-engine identifier's (atomic, checksummed, the previous version
    kept beside it): a refused file falls back to that previous version
    (:meth:`IdentifierStage.restore`). When neither can be restored, this engine alone starts
    from ``config``, says so in its diagnostics (``state_error``), and the refused files are
    moved aside (``<file>.unreadable``) so that saving the new state never destroys them.
    """

    def __init__(self, namespace: str, config: IdentifierConfig, state_file: str = '',
                 load_state: bool = True, save_every: int = 0, publish_prior: bool = True,
                 guard: Optional[GuardSettings] = None):
        self.namespace = namespace
        self.state_file = state_file
        self.save_every = int(save_every)
        self.publish_prior = publish_prior
        self.state_error = ''
        self.state_refused = ''
        self.restored = False
        stage = None
        path = Path(state_file) if state_file else None
        if path is not None and load_state and (path.is_file() or previous_path(path).is_file()):
            try:
                restored = IdentifierStage.restore(path, guard)
            except (InputError, OSError) as exc:
                self.state_error = f'cannot restore {state_file}: {exc}'
                for refused in (path, previous_path(path)):
                    if refused.is_file():
                        self._move_aside(str(refused))
            else:
                stage, self.restored = restored.stage, True
                if restored.refused:
                    self.state_refused = (f'{restored.refused}; restored the previous state '
                                          f'{restored.path.name} instead')
        self.stage = stage or IdentifierStage(MLOSELM(config), guard=guard)
        self.decoder = SerializedSampleDecoder()
        ident = self.stage.identifier.config
        self._prior_writer = JointStateWriter([SAMPLE_INDEX, *ident.state_names,
                                               *ident.output_names])
        self._model_writer: Optional[MultiArrayWriter] = None
        self._layout = None
        self._since_save = 0
        self.n_save_failures = 0
        self.status = IdentifierStatus()
        self.failures = Failures()
        #: The models of the last sample message, in order (released held samples first), for
        #: an in-process predictor.
        self.last_models: List = []
        #: Stamp of the latest accepted sample (the diagnostics' time base), or the restored
        #: model's.
        self.last_stamp_ns = 0
        model = self.stage.identifier.model
        if self.restored and model is not None:
            self.last_stamp_ns = int(round(model.t_s * 1e9))

    def _move_aside(self, path: str) -> None:
        try:
            os.replace(path, path + UNREADABLE)
            self.state_error += f' (kept as {Path(path).name}{UNREADABLE})'
        except OSError as exc:
            self.state_error += f'; could not move it aside: {exc}'
            self.state_file = ''   # never overwrite a state that could not be read

    def on_sample(self, raw: bytes) -> Tuple[List[bytes], List[bytes]]:
        """
        Identify one serialized sample; return the model and a-priori error bytes it gives.

        A held sample gives nothing yet; a sample that releases held ones gives their models
        and errors first, in order.
        """
        out = self.stage.process_serialized(raw, self.decoder)
        models, priors = [], []
        self.last_models = []
        for item in (*out.released, out):
            if not item.accepted:
                continue
            self.last_stamp_ns = item.sample.stamp_ns
            if item.model is not None:
                self.last_models.append(item.model)
                models.append(self.model_bytes(item.model))
            error = item.result.error_pct
            if self.publish_prior and error is not None:
                row = np.empty(1 + len(error))
                row[0] = item.sample.k
                row[1:] = error
                priors.append(self._prior_writer.serialize(item.sample.stamp_ns, row))
            if self.state_file and self.save_every:
                self._since_save += 1
                if self._since_save >= self.save_every:
                    self._since_save = 0
                    self.save()
        return models, priors

    def set_save_every(self, value: int) -> None:
        """Save every ``value`` accepted samples from now on (0: on exit only)."""
        self.save_every, self._since_save = int(value), 0

    def model_bytes(self, model) -> bytes:
        """Serialize a model (the model topic's Float64MultiArray layout)."""
        layout, data = encode_model(model)
        if layout != self._layout:
            self._layout = layout
            self._model_writer = MultiArrayWriter(layout)
        return self._model_writer.serialize(data)

    def restored_model(self) -> Optional[bytes]:
        """Return the restored latest model, for late joiners at once (None if not restored)."""
        model = self.stage.identifier.model
        if not self.restored or model is None:
            return None
        return self.model_bytes(replace(model, k=model.k - self.stage.k_offset))

    def save(self) -> Optional[str]:
        """Save this engine's state atomically (when it has a file); return an error or None."""
        if not self.state_file or not self.stage.identifier.n_samples:
            return None
        try:
            self.stage.save(self.state_file)
        except (InputError, OSError) as exc:
            self.n_save_failures += 1
            return f'cannot save {self.state_file} (the previous file is kept): {exc}'
        return None

    def diagnostics(self) -> Status:
        """Return ``(level, message, values)`` of this engine's identifier."""
        level, message, values = self.status.report(self.stage, self.n_save_failures)
        values['state_file'] = self.state_file
        values['restored'] = str(self.restored)
        values.update(self.failures.values())
        if self.failures.count:
            level = max(level, WARN)
        if self.state_refused:
            values['state_refused'] = self.state_refused
            level = max(level, WARN)
        if self.state_error:
            values['state_error'] = self.state_error
            level = max(level, WARN)
            if message in ('identifying', 'waiting for samples'):
                message = f'started fresh: {self.state_error}'
        return level, message, values


class EnginePredictor:
    """One engine's predictor: serialized samples and models in, forecasts and errors out."""

    def __init__(self, namespace: str, horizon: int = 5, window: int = 2000,
                 sample_period_s: float = 0.02, guard: Optional[GuardSettings] = None,
                 start_state: str = 'filtered', forecast_invalid: bool = True):
        self.namespace = namespace
        self.stage = PredictorStage(horizon=horizon, window=window, guard=guard,
                                    start_state=start_state, forecast_invalid=forecast_invalid)
        self.sample_period_s = float(sample_period_s)
        self.sample_decoder = SerializedSampleDecoder()
        self.model_decoder = SerializedModelDecoder()
        self.n_bad_models = 0
        self.n_bad_samples = 0
        self.last_error = ''
        self.failures = Failures()
        self.status = PredictorStatus()
        #: Stamp of the latest sample decoded (the diagnostics' time base).
        self.last_stamp_ns = 0
        self._writers: Dict[Tuple[str, ...], Tuple[TrajectoryWriter, JointStateWriter]] = {}

    def on_sample(self, raw: bytes) -> Tuple[List[bytes], List[bytes]]:
        """Store a serialized sample; return the forecasts it completes and errors it scores."""
        try:
            sample = self.sample_decoder.decode(raw)
        except SampleError as exc:
            self.n_bad_samples += 1
            self.last_error = f'sample rejected: {exc}'
            return [], []
        self.last_stamp_ns = max(self.last_stamp_ns, sample.stamp_ns)
        return self._serialize(*self.stage.add_sample(sample))

    def on_model(self, raw: bytes) -> Tuple[List[bytes], List[bytes]]:
        """Take a serialized model; return its forecast (if its sample is known) and errors."""
        try:
            model = self.model_decoder.decode(raw)
        except InputError as exc:
            self.n_bad_models += 1
            self.last_error = f'model rejected: {exc}'
            return [], []
        return self._serialize(*self.stage.add_model(model))

    def add_model(self, model) -> Tuple[List[bytes], List[bytes]]:
        """Take a model handed over in-process (an identifier stage of the same process)."""
        return self._serialize(*self.stage.add_model(model))

    def set_sample_period(self, value: float) -> None:
        """Use ``value`` (s) for the forecasts' time_from_start from now on."""
        self.sample_period_s = float(value)
        self._writers.clear()

    def _writers_of(self, names: Tuple[str, ...]):
        writers = self._writers.get(names)
        if writers is None:
            steps = range(1, self.stage.horizon + 1)
            durations = [int(round(j * self.sample_period_s * 1e9)) for j in steps]
            writers = (TrajectoryWriter(names, durations),
                       JointStateWriter([SAMPLE_INDEX, 'horizon', *names]))
            self._writers[names] = writers
        return writers

    def _serialize(self, forecasts, errors) -> Tuple[List[bytes], List[bytes]]:
        out_forecasts = []
        for record in forecasts:
            writer = self._writers_of(record.names)[0]
            out_forecasts.append(writer.serialize(record.stamp_ns, record.forecast.y[1:]))
        out_errors = []
        for error in errors:
            writer = self._writers_of(error.names)[1]
            row = np.empty(2 + len(error.error_pct))
            row[0], row[1] = error.k, error.horizon
            row[2:] = error.error_pct
            out_errors.append(writer.serialize(error.stamp_ns, row))
        return out_forecasts, out_errors

    def diagnostics(self) -> Status:
        """Return ``(level, message, values)`` of this engine's predictor."""
        level, message, values = self.status.report(self.stage, self.n_bad_models,
                                                    self.n_bad_samples, self.last_error)
        values.update(self.failures.values())
        return (max(level, WARN) if self.failures.count else level), message, values
