"""
What the identifier and predictor report in their diagnostics, for one engine, without rclpy.

The single-engine nodes and the multi-engine ones publish the same key/values and the same
level and message per engine, so a consumer cannot tell them apart. Levels are the numbers of
``diagnostic_msgs/DiagnosticStatus`` (:data:`OK`, :data:`WARN`, :data:`ERROR`).
"""

from typing import Dict, Tuple

from lpv_ident.ros.stages import IdentifierStage, PredictorStage

OK, WARN, ERROR = 0, 1, 2
Status = Tuple[int, str, Dict[str, str]]


def identifier_status(stage: IdentifierStage, rejected_seen: int) -> Status:
    """
    Return ``(level, message, values)`` of an identifier stage.

    ``rejected_seen`` is the rejection count of the previous report: new rejections warn.
    """
    values = stage.diagnostics()
    rejected = sum(stage.rejected.values())
    level, message = OK, 'identifying'
    if values.get('P.positive_definite') == 'False':
        level, message = ERROR, 'covariance P lost positive definiteness'
    elif rejected > rejected_seen:
        level = WARN
        message = f'{rejected - rejected_seen} sample(s) rejected since last report'
    elif stage.n_models == 0:
        message = 'waiting for samples'
    elif values.get('model.valid') == 'False':
        level = WARN
        message = f'model not to be trusted: {values["model.reasons"]}'
    return level, message, values


def predictor_status(stage: PredictorStage, models_rejected: int, samples_rejected: int,
                     last_error: str) -> Status:
    """Return ``(level, message, values)`` of a predictor stage and its decoding counters."""
    values = {'samples': stage.n_samples, 'models': stage.n_models,
              'forecasts': stage.n_forecasts, 'errors_scored': stage.n_errors,
              'stream_resets': stage.n_stream_resets, 'models_rejected': models_rejected,
              'samples_rejected': samples_rejected, 'horizon': stage.horizon,
              'last_error': last_error}
    if stage.stats is not None:
        for name, mean, worst in zip(stage.stats.names, stage.stats.mean_abs(),
                                     stage.stats.max_abs):
            values[f'mean_abs_error_pct.{name}'] = f'{mean:.6g}'
            values[f'max_abs_error_pct.{name}'] = f'{worst:.6g}'
    level = WARN if models_rejected else OK
    message = 'forecasting' if stage.n_forecasts else 'waiting for models and samples'
    return level, message, {key: str(value) for key, value in values.items()}
