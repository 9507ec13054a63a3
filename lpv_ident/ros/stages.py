"""
The identifier and predictor stages of the node suite, as plain rclpy-free objects.

The identifier and predictor nodes only translate messages into calls of these stages, and the
offline bag replay (:mod:`lpv_ident.ros.replay`) calls the very same stages, which is why a replay
reproduces the live models bit for bit.

- :class:`IdentifierStage`: sample fields -> validation (:mod:`lpv_ident.ros.sample_codec`) ->
  :meth:`MLOSELM.step` -> the LPV model of sample k, with rejection counters per reason.
- :class:`PredictorStage`: models and samples -> the k+p forecast of Eqs. 19-20 with the
  inputs held at u(k) (online, future inputs are unknown) -> once sample k+p arrives, the
  realized relative error in percent of each output (the Eq. 15 metric applied to Eq. 20).
"""

from collections import deque
from dataclasses import dataclass, replace
import json
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

from lpv_ident.identification.lpv_model import LPVModel
from lpv_ident.identification.mlos_elm import MLOSELM, StepResult
from lpv_ident.identification.normalization import Normalizer
from lpv_ident.identification.prediction import Forecast, predict, relative_error_pct
from lpv_ident.ros.sample_codec import decode_sample, DecodedSample, SampleError, SequenceGuard
from lpv_ident.utils.validation import InputError
import numpy as np


@dataclass(frozen=True)
class IdentifierOutput:
    """What the identifier stage made of one sample message."""

    sample: Optional[DecodedSample]
    accepted: bool
    reason: Optional[str] = None
    detail: str = ''
    result: Optional[StepResult] = None
    model: Optional[LPVModel] = None
    new_stream: bool = False


class IdentifierStage:
    """
    Validate samples and run MLOS-ELM on them; the models carry the source's sample index.

    A restarted source (a new ``stream_id``; sources without one are never taken for restarted:
    their older indices are rejected) starts a new stream: the identifier keeps its weights but
    re-primes (no training pair across the restart). A restored stage remembers the stream.
    Internally the core sees one increasing index, ``core k = sample k + k_offset``.
    """

    def __init__(self, identifier: MLOSELM, last_errors: int = 5):
        self.identifier = identifier
        config = identifier.config
        self.state_names = config.state_names
        self.input_names = config.input_names
        self.output_names = config.output_names
        self.required = config.signal_names
        self.guard = SequenceGuard()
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

    def _reject(self, sample, reason: str, detail: str) -> IdentifierOutput:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.last_errors.append(f'{reason}: {detail}')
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
            new_stream = self.guard.check(sample)
        except SampleError as exc:
            return self._reject(None, exc.reason, str(exc))
        core = self.identifier
        offset = self.k_offset
        if new_stream and core.last_k is not None:
            # Leave a gap of one index so that the core re-primes instead of training.
            offset = core.last_k + 2 - sample.k
        result = core.step(sample.k + offset, sample.vector(self.state_names),
                           sample.vector(self.input_names), sample.vector(self.output_names),
                           t_s=sample.stamp_ns * 1e-9)
        if not result.accepted:
            return self._reject(sample, result.reason, result.detail)
        self.k_offset = offset
        self.guard.commit(sample)
        self.n_streams += int(new_stream)
        model = None
        if result.model is not None:
            model = result.model
            if model.k != sample.k:
                model = replace(model, k=sample.k)
            self.n_models += 1
        return IdentifierOutput(sample=sample, accepted=True, result=result, model=model,
                                new_stream=new_stream)

    def save(self, path) -> None:
        """Save the core state to ``path`` and the stream bookkeeping beside it (JSON)."""
        self.identifier.save(path)
        side = {'k_offset': self.k_offset, 'stream_id': self.guard.stream_id,
                'last_k': self.guard.last_k, 'last_stamp_ns': self.guard.last_stamp_ns}
        Path(str(path) + '.stream.json').write_text(json.dumps(side), encoding='utf-8')

    @classmethod
    def load(cls, path) -> 'IdentifierStage':
        """Restore a stage saved with :meth:`save`; it continues the model sequence."""
        stage = cls(MLOSELM.load(path))
        side = Path(str(path) + '.stream.json')
        if side.is_file():
            data = json.loads(side.read_text(encoding='utf-8'))
            stage.k_offset = int(data['k_offset'])
            stage.guard.stream_id = data['stream_id']
            stage.guard.last_k = data['last_k']
            stage.guard.last_stamp_ns = data['last_stamp_ns']
        return stage

    def diagnostics(self) -> Dict[str, str]:
        """Key/value health report: counters, rejections by reason, covariance health."""
        core = self.identifier
        values = {'messages': self.n_messages, 'models': self.n_models,
                  'streams': self.n_streams, 'samples_accepted': core.n_samples,
                  'updates': core.n_updates, 'trained_pairs': core.n_trained,
                  'gaps': core.n_gaps, 'p_resets': core.n_p_resets,
                  'numerical_skips': core.n_numerical_skips,
                  'rejected_total': sum(self.rejected.values()),
                  'last_k': self.guard.last_k}
        values.update({f'rejected.{reason}': n for reason, n in sorted(self.rejected.items())})
        values['gated'] = core.n_gated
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


class PredictorStage:
    """
    Forecast k..k+p from each model and its sample; score the forecast when k+p arrives.

    Models and samples may arrive in either order: a model waits for its sample and a
    forecast for its target sample, within a window of ``window`` samples.
    """

    def __init__(self, horizon: int = 5, window: int = 2000):
        if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
            raise InputError(f'horizon must be an integer >= 1, got {horizon!r}')
        self.horizon = horizon
        self.window = max(int(window), horizon + 2)
        self.samples: Dict[int, DecodedSample] = {}
        self.waiting_models: Dict[int, LPVModel] = {}
        self.pending: Dict[int, Tuple[Forecast, Tuple[str, ...]]] = {}
        self.stream_id: Optional[int] = None
        self.latest_k: Optional[int] = None
        self.n_samples = 0
        self.n_models = 0
        self.n_forecasts = 0
        self.n_errors = 0
        self.n_stream_resets = 0
        self.n_unusable = 0
        self._floor: Optional[int] = None
        self.stats: Optional[ErrorStats] = None

    def warm_up(self) -> None:
        """
        Run one throwaway forecast before the first real model.

        The compiled propagation kernel loads on its first call (a few hundred ms from
        numba's cache, seconds to build); a node should not stall on it mid-stream.
        """
        names = ('x0', 'x1', 'u0', 'o0')
        model = LPVModel(k=0, t_s=0.0, alpha=0.0, alpha_norm=0.0, A=0.5 * np.eye(2),
                         B=np.ones((2, 1)), C=np.ones((3, 2)), D=np.zeros((3, 1)),
                         state_names=names[:2], input_names=names[2:3],
                         output_names=names[3:], normalizer=Normalizer(names, -np.ones(4),
                                                                       np.ones(4)))
        predict(model, np.zeros(2), self.horizon, u0=np.zeros(1))

    def _reset(self) -> None:
        self.samples.clear()
        self.waiting_models.clear()
        self.pending.clear()
        self.latest_k = None
        self._floor = None
        self.n_stream_resets += 1

    def _prune(self) -> None:
        oldest = self.latest_k - self.window
        if self._floor is None or oldest - self._floor > 4 * self.window:
            # First call or a jump: sweep every key once.
            for table in (self.samples, self.waiting_models, self.pending):
                for k in [k for k in table if k < oldest]:
                    del table[k]
        else:
            for k in range(self._floor, oldest):
                self.samples.pop(k, None)
                self.waiting_models.pop(k, None)
                self.pending.pop(k, None)
        self._floor = max(oldest, self._floor or oldest)

    def add_sample(self, sample: DecodedSample
                   ) -> Tuple[List[ForecastRecord], List[RealizedError]]:
        """Store a sample; return forecasts it completes and errors it realizes."""
        restarted = (self.latest_k is not None and
                     ((sample.stream_id is not None and sample.stream_id != self.stream_id)
                      or sample.k < self.latest_k - self.window))
        if restarted:
            self._reset()
        self.stream_id = sample.stream_id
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
        sample = self.samples.get(model.k)
        if sample is None:
            if self.latest_k is None or model.k >= self.latest_k - self.window:
                self.waiting_models[model.k] = model
                if len(self.waiting_models) > self.window:
                    del self.waiting_models[min(self.waiting_models)]
            return [], []
        return self._forecast(model, sample)

    def _forecast(self, model: LPVModel, sample: DecodedSample):
        try:
            x0 = sample.vector(model.state_names)
            u0 = sample.vector(model.input_names)
        except KeyError:
            self.n_unusable += 1
            return [], []
        # Eqs. 19-20 with u held at u(k) over the horizon.
        forecast = predict(model, x0, self.horizon, u0=u0)
        self.pending[model.k] = (forecast, model.y_names)
        self.n_forecasts += 1
        record = ForecastRecord(k=model.k, stamp_ns=sample.stamp_ns,
                                names=tuple(model.y_names), forecast=forecast)
        return [record], self._score(model.k)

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
            self.n_unusable += 1
            return []
        error = relative_error_pct(forecast.y[self.horizon], actual)
        if self.stats is None:
            self.stats = ErrorStats(names)
        self.stats.add(error)
        self.n_errors += 1
        return [RealizedError(k=k, horizon=self.horizon, stamp_ns=target.stamp_ns,
                              names=tuple(names), error_pct=error)]
