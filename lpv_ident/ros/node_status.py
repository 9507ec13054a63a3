"""
What the identifier and predictor report in their diagnostics, for one engine, without rclpy.

The single-engine nodes and the multi-engine ones publish the same key/values and the same
level and message per engine, so a consumer cannot tell them apart. Levels are the numbers of
``diagnostic_msgs/DiagnosticStatus`` (:data:`OK`, :data:`WARN`, :data:`ERROR`). A report
compares counters with the previous report, so each engine keeps its own status object.
"""

from typing import Dict, Tuple

from lpv_ident.ros.stages import IdentifierStage, PredictorStage

OK, WARN, ERROR = 0, 1, 2
Status = Tuple[int, str, Dict[str, str]]


class IdentifierStatus:
    """The diagnostics of one identifier stage, report after report."""

    def __init__(self):
        self._seen: Dict[str, int] = {}

    def _since_last(self, key: str, value: int) -> int:
        """Return how much the counter ``key`` grew since the previous report."""
        grown = value - self._seen.get(key, 0)
        self._seen[key] = value
        return grown

    def report(self, stage: IdentifierStage, n_save_failures: int) -> Status:
        """Return ``(level, message, values)``: counters, rejections, losses, P's health."""
        values = stage.diagnostics()
        values['save_failures'] = str(n_save_failures)
        rejected = self._since_last('rejected', sum(stage.rejected.values()))
        other = self._since_last('other', stage.rejected.get('other_stream', 0))
        jumps = self._since_last('jumps', sum(stage.rejected.get(r, 0) for r in (
            'index_jump', 'stamp_jump', 'stamp_order')))
        moves = self._since_last('moves', stage.guard.n_resyncs + stage.guard.n_stream_switches)
        accepted = self._since_last('accepted', stage.identifier.n_samples)
        missing = self._since_last('missing', stage.guard.samples_missing)
        failures = self._since_last('failures', n_save_failures)
        level, message = OK, 'identifying'
        if values.get('P.positive_definite') == 'False':
            level, message = ERROR, 'covariance P lost positive definiteness'
        elif other:
            level = ERROR
            message = (f'two sources on the sample topic: {other} sample(s) of a stream other '
                       f'than {stage.guard.stream_id} rejected since last report')
        elif failures:
            level, message = ERROR, f'{failures} state save(s) failed'
        elif not accepted and (jumps or stage.guard.n_held):
            # Samples keep coming and none continues the sequence: not a replay (those are
            # only WARN below), the source has jumped or the stream is blocked.
            level = ERROR
            message = (f'no sample accepted since last report: {jumps} jump(s) rejected, '
                       f'{stage.guard.n_held} held')
        elif jumps or moves or stage.guard.n_held:
            level = WARN
            message = (f'sequence: {jumps} jump(s) rejected, {stage.guard.n_held} held, '
                       f'{moves} resynchronization(s) since last report')
        elif rejected:
            level = WARN
            message = f'{rejected} sample(s) rejected since last report'
        elif missing:
            level = WARN
            message = f'{missing} sample(s) lost upstream since last report'
        elif stage.n_models == 0:
            message = 'waiting for samples'
        elif values.get('model.valid') == 'False':
            level = WARN
            message = f'model not to be trusted: {values["model.reasons"]}'
        return level, message, values


class PredictorStatus:
    """The diagnostics of one predictor stage, report after report."""

    def __init__(self):
        self._lost_seen = 0
        self._invalid_seen = 0

    def report(self, stage: PredictorStage, models_rejected: int, samples_rejected: int,
               last_error: str) -> Status:
        """Return ``(level, message, values)``: counts, losses, the error statistics."""
        values = {'samples': stage.n_samples, 'models': stage.n_models,
                  'forecasts': stage.n_forecasts, 'errors_scored': stage.n_errors,
                  'stream_resets': stage.n_stream_resets, 'models_rejected': models_rejected,
                  'samples_rejected': samples_rejected, 'horizon': stage.horizon,
                  'start_state': stage.start_state, 'last_error': last_error}
        observer = stage.observer
        if observer is not None:
            values['observer_restarts'] = observer.n_restarts
            for name, sigma, gated in zip(stage.observer_names, observer.noise_pct,
                                          observer.n_gated):
                values[f'noise_pct.{name}'] = f'{sigma:.4g}'
                values[f'observer_gated.{name}'] = int(gated)
        values.update({f'loss.{key}': n for key, n in stage.accounting().items()})
        if stage.stats is not None:
            for name, mean, worst in zip(stage.stats.names, stage.stats.mean_abs(),
                                         stage.stats.max_abs):
                values[f'mean_abs_error_pct.{name}'] = f'{mean:.6g}'
                values[f'max_abs_error_pct.{name}'] = f'{worst:.6g}'
        # models left out on purpose (forecast_invalid_models: false) are not losses
        invalid = stage.models_dropped.get('invalid', 0)
        lost = (sum(stage.models_dropped.values()) - invalid
                + sum(stage.forecasts_unscored.values())
                + stage.guard.samples_missing + sum(stage.samples_rejected.values()))
        grown, self._lost_seen = lost - self._lost_seen, lost
        withheld, self._invalid_seen = invalid - self._invalid_seen, invalid
        level = WARN if (models_rejected or grown or withheld) else OK
        message = 'forecasting' if stage.n_forecasts else 'waiting for models and samples'
        if withheld:
            message = (f'{withheld} model(s) not valid since last report, not forecast '
                       '(loss.models_dropped.invalid)')
        if grown:
            message = (f'{grown} sample(s), model(s) or forecast(s) lost since last report '
                       '(loss.* keys)')
        return level, message, {key: str(value) for key, value in values.items()}
