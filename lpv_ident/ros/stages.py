"""
The identifier and predictor stages of the node suite, as plain rclpy-free objects.

The identifier and predictor nodes only translate messages into calls of these stages, and the
offline bag replay (:mod:`lpv_ident.ros.replay`) calls the very same stages, which is why a replay
reproduces the live models bit for bit.

- :class:`IdentifierStage`: sample fields -> validation (:mod:`lpv_ident.ros.sample_codec`) ->
  :meth:`MLOSELM.step` -> the LPV model of sample k, with rejection counters per reason.
- :class:`PredictorStage`: models and samples -> the k+p forecast of Eqs. 19-20 with the
  inputs held at u(k) (online, future inputs are unknown), from the measured state or from a
  Kalman filter's estimate of it (:mod:`lpv_ident.identification.state_observer`) -> once
  sample k+p arrives, the realized relative error in percent of each output (the Eq. 15
  metric applied to Eq. 20).
"""

from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

from lpv_ident.identification.lpv_model import LPVModel
from lpv_ident.identification.mlos_elm import MLOSELM, StepResult
from lpv_ident.identification.normalization import Normalizer
from lpv_ident.identification.prediction import Forecast, predict, relative_error_pct
from lpv_ident.identification.state_observer import (DISTURBANCE_SAMPLES, MATCHING_SAMPLES,
                                                     PROCESS_FLOOR, START_STATES,
                                                     StateObserver)
from lpv_ident.ros.sample_codec import decode_sample, DecodedSample, SampleError
from lpv_ident.ros.sequence_guard import GuardSettings, SequenceGuard
from lpv_ident.utils.atomic_file import previous_path
from lpv_ident.utils.state_archive import read_state, StateError, write_state
from lpv_ident.utils.validation import as_int, InputError
import numpy as np


@dataclass(frozen=True)
class IdentifierOutput:
    """
    What the identifier stage made of one sample message.

    ``held`` marks a sample the sequence guard keeps as a candidate (not yet accepted nor
    rejected, ``reason`` says why). ``released`` holds the outputs of earlier held samples
    that this message released (a resynchronized or switched stream), in order, before this
    one: a node publishes their models first.
    """

    sample: Optional[DecodedSample]
    accepted: bool
    reason: Optional[str] = None
    detail: str = ''
    result: Optional[StepResult] = None
    model: Optional[LPVModel] = None
    new_stream: bool = False
    held: bool = False
    released: Tuple['IdentifierOutput', ...] = ()


@dataclass(frozen=True)
class RestoredStage:
    """A stage restored from a state file, which file it came from, and what was refused."""

    stage: 'IdentifierStage'
    path: Path
    refused: str = ''


class IdentifierStage:
    """
    Validate samples and run MLOS-ELM on them; the models carry the source's sample index.

    Every sample passes the :class:`~lpv_ident.ros.sequence_guard.SequenceGuard` (order,
    bounded jumps, one stream at a time) before the core sees it. A new stream (a restarted
    source, or a resynchronized one) keeps the weights but re-primes: no training pair across
    it. Internally the core sees one increasing index, ``core k = sample k + k_offset``. The
    saved state holds the core and this bookkeeping in one file.
    """

    def __init__(self, identifier: MLOSELM, last_errors: int = 5,
                 guard: Optional[GuardSettings] = None):
        self.identifier = identifier
        config = identifier.config
        self.state_names = config.state_names
        self.input_names = config.input_names
        self.output_names = config.output_names
        self.required = config.signal_names
        self.guard = SequenceGuard(guard)
        self.k_offset = 0
        self.n_messages = 0
        self.n_models = 0
        self.n_streams = 0
        self.rejected: Dict[str, int] = {}
        self.last_errors = deque(maxlen=last_errors)

    def warm_up(self) -> None:
        """
        Run a throwaway copy of the identifier over three synthetic samples.

        This compiles the core's kernels (seconds on a fresh install, nothing once cached)
        before the first real sample, so that a node never stalls on it.
        """
        config = self.identifier.config
        spare = MLOSELM(config, W=self.identifier.W, b=self.identifier.b)
        norm = config.normalizer()
        nx, nu = len(config.state_names), len(config.input_names)
        for k, shift in enumerate((0.0, 0.1, -0.1)):
            values = norm.center + shift * norm.half_span * (1.0 + np.arange(norm.center.size))
            spare.step(k, values[:nx], values[nx:nx + nu], values[nx + nu:], t_s=0.02 * k)

    def _count(self, reason: str, detail: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_errors.append(f'{reason}: {detail}')

    def _reject(self, sample, reason: str, detail: str) -> IdentifierOutput:
        self._count(reason, detail)
        return IdentifierOutput(sample=sample, accepted=False, reason=reason, detail=detail)

    def process(self, names: Sequence[str], position, stamp_ns: int) -> IdentifierOutput:
        """Handle the fields of one sample message; never raises for a bad sample."""
        return self._process(lambda: decode_sample(names, position, stamp_ns, self.required))

    def process_serialized(self, raw: bytes, decoder) -> IdentifierOutput:
        """
        Handle one serialized sample message; never raises for a bad sample.

        ``decoder`` is a :class:`~lpv_ident.ros.sample_serialized.SerializedSampleDecoder`
        (its ``decode(raw, required)`` validates as :func:`decode_sample` does).
        """
        return self._process(lambda: decoder.decode(raw, self.required))

    def _process(self, decode) -> IdentifierOutput:
        self.n_messages += 1
        try:
            sample = decode()
        except SampleError as exc:
            return self._reject(None, exc.reason, str(exc))
        # A stage restored from a core-only state has no lock: its first sample re-primes.
        unlocked_restore = not self.guard.locked and self.identifier.last_k is not None
        admission = self.guard.admit(sample)
        own = None
        for refused, reason, detail in admission.rejected:
            self._count(reason, detail)
            if refused is sample:
                own = IdentifierOutput(sample=sample, accepted=False, reason=reason,
                                       detail=detail)
        if admission.held:
            return IdentifierOutput(sample=sample, accepted=False, reason=admission.reason,
                                    detail=admission.detail, held=True)
        if not admission.accepted:
            return own
        outputs = []
        new_stream = admission.new_stream or unlocked_restore
        for candidate in admission.accepted:
            out = self._identify(candidate, new_stream, admission.switched_stream)
            new_stream = new_stream and not out.accepted
            outputs.append(out)
        if len(outputs) == 1:
            return outputs[0]
        return replace(outputs[-1], released=tuple(outputs[:-1]))

    def _identify(self, sample: DecodedSample, new_stream: bool,
                  switched: bool) -> IdentifierOutput:
        """Run the core on one admitted sample; commit it to the guard when accepted."""
        core = self.identifier
        offset = self.k_offset
        if new_stream and core.last_k is not None:
            # Leave a gap of one index so that the core re-primes instead of training.
            offset = core.last_k + 2 - sample.k
        result = core.step(sample.k + offset, sample.vector(self.state_names),
                           sample.vector(self.input_names), sample.vector(self.output_names),
                           t_s=sample.stamp_ns * 1e-9)
        if not result.accepted:
            self.guard.refused(sample)
            return self._reject(sample, result.reason, result.detail)
        self.k_offset = offset
        self.guard.commit(sample)
        self.n_streams += int(new_stream and switched)
        model = None
        if result.model is not None:
            model = result.model
            if model.k != sample.k:
                model = replace(model, k=sample.k)
            self.n_models += 1
        return IdentifierOutput(sample=sample, accepted=True, result=result, model=model,
                                new_stream=new_stream)

    def save(self, path: Union[str, Path]) -> None:
        """
        Save the core state and the stream bookkeeping to ``path``, one atomic file.

        The state is validated as a load would first: a state that could not be restored (P
        no longer positive definite, say) raises StateError and the file on disk is kept.
        """
        meta, arrays = self.identifier.state()
        meta['stream'] = dict(self.guard.state(), k_offset=self.k_offset)
        MLOSELM.from_state(meta, arrays, f'state to save to {path}')
        write_state(path, meta, arrays)

    @classmethod
    def load(cls, path: Union[str, Path],
             guard: Optional[GuardSettings] = None) -> 'IdentifierStage':
        """Restore a stage saved with :meth:`save`; raise StateError if it is not intact."""
        meta, arrays = read_state(path)
        stage = cls(MLOSELM.from_state(meta, arrays, str(path)), guard=guard)
        stream = meta.get('stream')
        if stream is not None:   # absent in a state saved by MLOSELM.save alone
            try:
                if not isinstance(stream, dict):
                    raise InputError(f'expected an object, got {stream!r}')
                offset = stream.get('k_offset')
                if isinstance(offset, bool) or not isinstance(offset, int):
                    raise InputError(f'k_offset must be an integer, got {offset!r}')
                stage.guard.restore(stream)
            except InputError as exc:
                raise StateError(f'{path}: invalid stream bookkeeping: {exc}') from exc
            stage.k_offset = offset
        return stage

    @classmethod
    def restore(cls, path: Union[str, Path],
                guard: Optional[GuardSettings] = None) -> RestoredStage:
        """
        Load ``path``, or the previous state kept beside it when ``path`` is refused.

        Raises StateError (one line, naming both files) when neither is intact.
        """
        path = Path(path)
        try:
            return RestoredStage(cls.load(path, guard), path)
        except StateError as first:
            fallback = previous_path(path)
            if not fallback.is_file():
                raise
            try:
                return RestoredStage(cls.load(fallback, guard), fallback, str(first))
            except StateError as second:
                raise StateError(f'{first}; the previous state is refused too: {second}'
                                 ) from second

    def diagnostics(self) -> Dict[str, str]:
        """Key/value health report: counters, rejections by reason, losses, covariance health."""
        core = self.identifier
        guard = self.guard
        values = {'messages': self.n_messages, 'models': self.n_models,
                  'streams': self.n_streams, 'samples_accepted': core.n_samples,
                  'updates': core.n_updates, 'trained_pairs': core.n_trained,
                  'gaps': core.n_gaps, 'samples_missing': guard.samples_missing,
                  'largest_gap': guard.largest_gap, 'p_resets': core.n_p_resets,
                  'numerical_skips': core.n_numerical_skips,
                  'rejected_total': sum(self.rejected.values()),
                  'held': guard.n_held, 'resyncs': guard.n_resyncs,
                  'stream_switches': guard.n_stream_switches, 'last_resync': guard.last_resync,
                  'stream_id': guard.stream_id, 'last_k': guard.last_k}
        values.update({f'rejected.{reason}': n for reason, n in sorted(self.rejected.items())})
        values['gated'] = core.n_gated
        if core.noise_pct is not None:
            values['noise_pct'] = f'{core.noise_pct:.4g}'
            values['iv_updates'], values['iv_weak'] = core.n_iv_updates, core.n_iv_weak
        model = core.model
        if model is not None and model.health is not None:
            values['model.valid'] = model.health.valid
            values['model.reasons'] = ','.join(model.health.reasons)
            values.update({f'model.error_pct.{name}': f'{value:.4g}' for name, value in
                           zip(model.y_names, model.health.error_pct)})
        values.update({f'P.{key}': value for key, value in core.covariance_health().items()})
        values['last_errors'] = ' | '.join(self.last_errors)
        return {key: str(value) for key, value in values.items()}


@dataclass(frozen=True)
class RealizedError:
    """Relative error (%) of the forecast made at ``k`` for instant ``k + horizon``."""

    k: int
    horizon: int
    stamp_ns: int
    names: Tuple[str, ...]
    error_pct: np.ndarray


@dataclass(frozen=True)
class ForecastRecord:
    """The forecast made from the model of sample ``k`` (stamp of k, y names, trajectories)."""

    k: int
    stamp_ns: int
    names: Tuple[str, ...]
    forecast: Forecast


class ErrorStats:
    """Running count, mean and max of |relative error| (%) per output."""

    def __init__(self, names: Sequence[str]):
        self.names = tuple(names)
        self.count = 0
        self.sum_abs = np.zeros(len(self.names))
        self.max_abs = np.zeros(len(self.names))

    def add(self, error_pct) -> None:
        """Account one error vector."""
        magnitude = np.abs(np.asarray(error_pct, dtype=np.float64))
        self.count += 1
        self.sum_abs += magnitude
        self.max_abs = np.maximum(self.max_abs, magnitude)

    def mean_abs(self) -> np.ndarray:
        """Return the mean |error| per output (NaN before the first error)."""
        return self.sum_abs / self.count if self.count else np.full(len(self.names), np.nan)

    def table(self) -> str:
        """Readable one-line-per-output summary."""
        rows = [f'  {name:>10s}: mean |e| {m:8.4f} %   max |e| {x:8.4f} %'
                for name, m, x in zip(self.names, self.mean_abs(), self.max_abs)]
        return '\n'.join(rows)


#: Predictor node parameters and the PredictorStage arguments they set.
STAGE_PARAMETERS = {'horizon': 'horizon', 'window': 'window', 'start_state': 'start_state',
                    'observer_matching_samples': 'matching_samples',
                    'observer_process_floor': 'process_floor',
                    'observer_disturbance_samples': 'disturbance_samples',
                    'forecast_invalid_models': 'forecast_invalid'}


def stage_arguments(parameters: Dict[str, object]) -> Dict[str, object]:
    """Return the PredictorStage arguments set by the predictor parameters present."""
    return {argument: parameters[name] for name, argument in STAGE_PARAMETERS.items()
            if name in parameters}


class PredictorStage:
    """
    Forecast k..k+p from each model and its sample; score the forecast when k+p arrives.

    Models and samples may arrive in either order: a model waits for its sample and a
    forecast for its target sample, within a window of ``window`` samples. Samples pass the
    same :class:`~lpv_ident.ros.sequence_guard.SequenceGuard` rules as in the identifier, so
    both lock onto the same stream. Every model received ends up forecast, dropped (counted
    per reason in ``models_dropped``) or still waiting; every forecast scored, unscored
    (``forecasts_unscored``) or still pending: :meth:`accounting` adds them up.

    ``start_state`` 'filtered' starts each forecast from the :class:`StateObserver` estimate
    of x(k) (every measured signal and the models' past; restarted from the measurement after
    a gap) and adds its output disturbance to the forecast outputs; 'measured' starts from
    the measured x(k) as Eq. 20 does.

    ``forecast_invalid`` False drops the models whose health says not valid (product mode's
    warm-up, error, covariance, stability, sensor-fault and excitation checks) after the
    filter has seen them, counted as ``models_dropped['invalid']``: the forecasts and errors
    are then those of trusted models only, the same values as with True.
    """

    def __init__(self, horizon: int = 5, window: int = 2000,
                 guard: Optional[GuardSettings] = None, start_state: str = 'filtered',
                 matching_samples: int = MATCHING_SAMPLES,
                 process_floor: float = PROCESS_FLOOR,
                 disturbance_samples: int = DISTURBANCE_SAMPLES,
                 forecast_invalid: bool = True):
        as_int('horizon', horizon, 1)
        if not isinstance(forecast_invalid, (bool, np.bool_)):
            raise InputError(f'forecast_invalid must be a bool, got {forecast_invalid!r}')
        self.forecast_invalid = bool(forecast_invalid)
        if start_state not in START_STATES:
            raise InputError(f'start_state must be one of {START_STATES}, got {start_state!r}')
        # Checked now, not at the first model.
        StateObserver(1, 1, 0, matching_samples, process_floor, disturbance_samples)
        self.start_state = start_state
        self.observer_settings = (int(matching_samples), float(process_floor),
                                  int(disturbance_samples))
        self.observer: Optional[StateObserver] = None
        self.observer_names: Tuple[str, ...] = ()
        self._observer_key = None
        self._observed_k: Optional[int] = None
        self.horizon = horizon
        self.window = max(int(window), horizon + 2)
        self.guard = SequenceGuard(guard)
        self.samples: Dict[int, DecodedSample] = {}
        self.waiting_models: Dict[int, LPVModel] = {}
        self.pending: Dict[int, Tuple[Forecast, Tuple[str, ...]]] = {}
        self.forecast_ks: Dict[int, None] = {}
        self.latest_k: Optional[int] = None
        self.n_samples = 0
        self.n_models = 0
        self.n_forecasts = 0
        self.n_errors = 0
        self.n_stream_resets = 0
        self.samples_rejected: Dict[str, int] = {}
        self.models_dropped: Dict[str, int] = {}
        self.forecasts_unscored: Dict[str, int] = {}
        self._floor: Optional[int] = None
        self.stats: Optional[ErrorStats] = None

    @property
    def n_unusable(self) -> int:
        """Return the models and forecasts whose signals did not match the samples'."""
        return self.models_dropped.get('unusable', 0) + self.forecasts_unscored.get(
            'unusable', 0)

    def warm_up(self) -> None:
        """
        Run one throwaway forecast before the first real model.

        The compiled propagation and filter kernels load on their first call (a few hundred ms
        from numba's cache, seconds to build); a node should not stall on them mid-stream.
        """
        names = ('x0', 'x1', 'u0', 'o0')
        model = LPVModel(k=0, t_s=0.0, alpha=0.0, alpha_norm=0.0, A=0.5 * np.eye(2),
                         B=np.ones((2, 1)), C=np.ones((3, 2)), D=np.zeros((3, 1)),
                         state_names=names[:2], input_names=names[2:3],
                         output_names=names[3:], normalizer=Normalizer(names, -np.ones(4),
                                                                       np.ones(4)))
        predict(model, np.zeros(2), self.horizon, u0=np.zeros(1))
        observer, physical = StateObserver(2, 1, 1), model.to_physical()
        # Four updates: the first starts the filter, the next two run before any noise
        # estimate exists (the diffuse start), the fourth runs (and loads) the compiled
        # filter and disturbance steps. Leaving that to the first real stream stalled the
        # node for the seconds a cold numba cache takes to compile them.
        for step in range(4):
            observer.update(physical, np.ones(2) + 0.01 * step, np.ones(1), np.ones(1))

    @staticmethod
    def _add(table: Dict[str, int], reason: str, count: int = 1) -> None:
        if count:
            table[reason] = table.get(reason, 0) + count

    def accounting(self) -> Dict[str, int]:
        """
        Where every model and forecast went; the two identities hold at every moment.

        models_received = forecasts + models_dropped + models_waiting;
        forecasts = forecasts_scored + forecasts_unscored + forecasts_pending.
        """
        values = {'samples': self.n_samples, 'samples_missing': self.guard.samples_missing,
                  'samples_rejected': sum(self.samples_rejected.values()),
                  'samples_held': self.guard.n_held,
                  'models_received': self.n_models, 'forecasts': self.n_forecasts,
                  'models_dropped': sum(self.models_dropped.values()),
                  'models_waiting': len(self.waiting_models),
                  'forecasts_scored': self.n_errors,
                  'forecasts_unscored': sum(self.forecasts_unscored.values()),
                  'forecasts_pending': len(self.pending)}
        for prefix, table in (('samples_rejected', self.samples_rejected),
                              ('models_dropped', self.models_dropped),
                              ('forecasts_unscored', self.forecasts_unscored)):
            values.update({f'{prefix}.{reason}': n for reason, n in sorted(table.items())})
        return values

    def _reset(self) -> None:
        self._add(self.models_dropped, 'stream_reset', len(self.waiting_models))
        self._add(self.forecasts_unscored, 'stream_reset', len(self.pending))
        self.samples.clear()
        self.waiting_models.clear()
        self.pending.clear()
        self.forecast_ks.clear()
        self.latest_k = None
        self._floor = None
        self._observed_k = None
        self.n_stream_resets += 1

    def _drop_below(self, k: int) -> None:
        """Forget what is kept for index ``k``, counting models and forecasts left unused."""
        self.samples.pop(k, None)
        self.forecast_ks.pop(k, None)
        if self.waiting_models.pop(k, None) is not None:
            self._add(self.models_dropped, 'no_sample')
        if self.pending.pop(k, None) is not None:
            self._add(self.forecasts_unscored, 'no_target')

    def _prune(self) -> None:
        oldest = self.latest_k - self.window
        if self._floor is None or oldest - self._floor > 4 * self.window:
            # First call or a jump: sweep every key once.
            keys = set(self.samples) | set(self.waiting_models) | set(self.pending) | set(
                self.forecast_ks)
            for k in keys:
                if k < oldest:
                    self._drop_below(k)
        else:
            for k in range(self._floor, oldest):
                self._drop_below(k)
        self._floor = max(oldest, self._floor or oldest)

    def add_sample(self, sample: DecodedSample
                   ) -> Tuple[List[ForecastRecord], List[RealizedError]]:
        """Admit a sample (sequence guard); return the forecasts and errors it completes."""
        admission = self.guard.admit(sample)
        for _, reason, _ in admission.rejected:
            self._add(self.samples_rejected, reason)
        forecasts, errors = [], []
        for i, admitted in enumerate(admission.accepted):
            if admission.new_stream and i == 0 and self.latest_k is not None:
                self._reset()
            self.guard.commit(admitted)
            more_forecasts, more_errors = self._store(admitted)
            forecasts += more_forecasts
            errors += more_errors
        return forecasts, errors

    def _store(self, sample: DecodedSample):
        self.n_samples += 1
        self.samples[sample.k] = sample
        if self.latest_k is None or sample.k > self.latest_k:
            self.latest_k = sample.k
        forecasts = []
        errors = []
        model = self.waiting_models.pop(sample.k, None)
        if model is not None:
            forecast, error = self._forecast(model, sample)
            forecasts += forecast
            errors += error
        errors += self._score(sample.k - self.horizon)
        self._prune()
        return forecasts, errors

    def add_model(self, model: LPVModel
                  ) -> Tuple[List[ForecastRecord], List[RealizedError]]:
        """Take the model of sample k; return its forecast (if k is known) and any error."""
        self.n_models += 1
        if model.k in self.forecast_ks:
            self._add(self.models_dropped, 'duplicate')
            return [], []
        sample = self.samples.get(model.k)
        if sample is None:
            if self.latest_k is None or model.k >= self.latest_k - self.window:
                if self.waiting_models.pop(model.k, None) is not None:
                    self._add(self.models_dropped, 'duplicate')
                self.waiting_models[model.k] = model
                if len(self.waiting_models) > self.window:
                    del self.waiting_models[min(self.waiting_models)]
                    self._add(self.models_dropped, 'overflow')
            else:
                self._add(self.models_dropped, 'too_old')
            return [], []
        return self._forecast(model, sample)

    def _forecast(self, model: LPVModel, sample: DecodedSample):
        try:
            x0 = sample.vector(model.state_names)
            u0 = sample.vector(model.input_names)
            offset = None
            if self.start_state == 'filtered':
                x0 = self._observe(model, x0, u0, sample.vector(model.output_names))
                offset = self.observer.disturbance
        except (KeyError, InputError):
            self._add(self.models_dropped, 'unusable')
            return [], []
        if not self.forecast_invalid and model.health is not None and not model.health.valid:
            self.forecast_ks[model.k] = None   # handled: a second copy is a duplicate
            self._add(self.models_dropped, 'invalid')
            return [], []
        # Eqs. 19-20 with u held at u(k) over the horizon.
        forecast = predict(model, x0, self.horizon, u0=u0, output_offset=offset)
        self.pending[model.k] = (forecast, model.y_names)
        self.forecast_ks[model.k] = None
        self.n_forecasts += 1
        record = ForecastRecord(k=model.k, stamp_ns=sample.stamp_ns,
                                names=tuple(model.y_names), forecast=forecast)
        return [record], self._score(model.k)

    def _observe(self, model: LPVModel, x_meas, u, y_meas) -> np.ndarray:
        """Return the observer's x(k|k); a gap or other signal names restart it."""
        names = (model.y_names, model.input_names)
        if self.observer is None or names != self._observer_key:
            self.observer = StateObserver(len(model.state_names), len(model.input_names),
                                          len(model.output_names), *self.observer_settings)
            self._observer_key = names
            self.observer_names = model.y_names
            self._observed_k = None
        restart = self._observed_k is None or model.k != self._observed_k + 1
        x0 = self.observer.update(model.to_physical(), x_meas, u, y_meas, restart=restart)
        self._observed_k = model.k
        return x0

    def _score(self, k: int) -> List[RealizedError]:
        entry = self.pending.get(k)
        target = self.samples.get(k + self.horizon)
        if entry is None or target is None:
            return []
        del self.pending[k]
        forecast, names = entry
        try:
            actual = target.vector(names)
        except KeyError:
            self._add(self.forecasts_unscored, 'unusable')
            return []
        error = relative_error_pct(forecast.y[self.horizon], actual)
        if self.stats is None:
            self.stats = ErrorStats(names)
        self.stats.add(error)
        self.n_errors += 1
        return [RealizedError(k=k, horizon=self.horizon, stamp_ns=target.stamp_ns,
                              names=tuple(names), error_pct=error)]
