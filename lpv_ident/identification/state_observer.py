"""
The start state of a forecast: a Kalman filter of x(k) on the identified model.

A k+p forecast run from the measured state x(k) inherits that measurement's noise, amplified
by the model (P3 is four to six times as sensitive to NG as NG itself). Every sample also
measures the outputs, and ``y = C x + D u + g`` ties them to the state, so a filter on the
identified model estimates x(k) from every measured signal and from the past:

    x(k|k-1) = A x(k-1|k-1) + B u(k-1) + f          (the model of sample k-1)
    z(k) = [x, outputs](k) = C x(k) + D u(k) + g + v (the model of sample k; C's state rows
                                                      are the identity)
    x(k|k) = x(k|k-1) + K (z(k) - z(k|k-1)),  K = P- C' (C P- C' + R)^-1

in physical units (the models of :meth:`LPVModel.to_physical`). Noise and model error are not
given but estimated:

- R, the sensor noise: each signal's sigma from the mean absolute second difference of
  consecutive samples, the estimator of the identifier's noise-adaptive prefilter
  (:func:`~lpv_ident.identification.product_kernels.update_noise_level`);
- Q (the state equation's error) and the output equation's error by covariance matching
  (Myers and Tapley 1976, "Adaptive sequential estimation with unknown noise statistics",
  IEEE TAC 21(4)): the running mean square of each innovation, over ``matching_samples``
  samples, minus what P and R explain. Q is kept at least ``process_floor``^2 times the
  state's sensor variance, so the filter never stops listening to the measurement.

The output equation of a recursively identified model lags the plant where the operating
point moves fast (the ends of speed ramps: P3 follows a fuel change the model has not yet
learned). As in offset-free MPC (Pannocchia and Rawlings 2003, "Disturbance models for
offset-free model-predictive control", AIChE J 49(2)), each output carries a disturbance d,
a random walk estimated from the residual y(k) - (C x(k|k) + D u(k) + g) by a scalar Kalman
filter whose walk variance is again matched to its innovations (over
``disturbance_samples``, at least ``process_floor``^2 R). A forecast adds d to its outputs
(:attr:`disturbance`, ``predict(..., output_offset=d)``).

A faulty sensor is left out rather than followed, as the identifier's gating does (same
thresholds): a channel whose innovation exceeds ``gate_sigma`` (8) predicted standard deviations
and 1 % of its value, or whose value has repeated for 50 samples while its noise estimate
says it should move, drops out of the correction, of the matching and of the disturbance
(``gated``, counted per channel in ``n_gated``); after 500 gated samples in a row the change
is taken as real. ``gate_sigma`` 0 turns this off.

On noise-free data R is ~0, the estimate is the measured state and d the present residual;
under noise the model's past and the outputs carry most of the information. A gap, a new
stream or a non-finite result restarts the filter from the measured state (``n_restarts``).
"""

from typing import Optional

from lpv_ident.identification.lpv_model import PhysicalLPVModel
from lpv_ident.identification.observer_kernels import (disturbance_step, state_step,
                                                       stuck_channels)
from lpv_ident.identification.product_kernels import C_NOISE_N, C_NOISE_RUN, update_noise_level
from lpv_ident.utils.validation import as_array, as_int, as_scalar, InputError
import numpy as np

#: Defaults: innovation averaging windows (samples) of the state and of the output
#: disturbance, and the process-noise floor (ratio to the sensor sigma).
MATCHING_SAMPLES = 100
DISTURBANCE_SAMPLES = 25
PROCESS_FLOOR = 0.1
#: Smallest noise sigma used, percent of the value (keeps the innovation covariance regular).
NOISE_FLOOR_PCT = 1e-4
#: Sensor-fault gating, as the identifier's defaults (IdentifierConfig.gate_sigma etc.).
GATE_SIGMA = 8.0
GATE_FLOOR = 0.01
STUCK_SAMPLES = 50
STUCK_NOISE_PCT = 0.01
GATE_RELEASE_SAMPLES = 500
#: Where a forecast starts: this filter's estimate of x(k), or the measured x(k) (Eq. 20).
START_STATES = ('filtered', 'measured')


class StateObserver:
    """
    Filtered state x(k|k) for forecasts, from the models and the measured samples in order.

    Call :meth:`update` once per sample with that sample's physical model; it returns the
    state estimate to start the sample's forecast from.
    """

    def __init__(self, n_x: int, n_u: int, n_outputs: int,
                 matching_samples: int = MATCHING_SAMPLES,
                 process_floor: float = PROCESS_FLOOR,
                 disturbance_samples: int = DISTURBANCE_SAMPLES,
                 gate_sigma: float = GATE_SIGMA):
        for name, value, low in (('n_x', n_x, 1), ('n_u', n_u, 1), ('n_outputs', n_outputs, 0),
                                 ('matching_samples', matching_samples, 1),
                                 ('disturbance_samples', disturbance_samples, 1)):
            as_int(name, value, low)
        self.process_floor = as_scalar('process_floor', process_floor, low=0.0)
        self.gate_sigma = as_scalar('gate_sigma', gate_sigma, low=0.0)
        self.n_x, self.n_u, self.n_outputs = int(n_x), int(n_u), int(n_outputs)
        self.matching_samples = int(matching_samples)
        self.disturbance_samples = int(disturbance_samples)
        n_raw, n_z = self.n_x + self.n_u + self.n_outputs, self.n_x + self.n_outputs
        # Noise estimator memory: raw(k-1), raw(k-2), sigma per measured signal, counters.
        self._o_raw, self._o_raw2, self._o_level = 0, n_raw, 2 * n_raw
        self._o_cnt = 2 * n_raw + n_z
        self._noise = np.zeros(self._o_cnt + max(C_NOISE_N, C_NOISE_RUN) + 1)
        self.n_restarts = 0
        self.n_updates = 0
        self.x: Optional[np.ndarray] = None
        self.P: Optional[np.ndarray] = None
        self._model: Optional[PhysicalLPVModel] = None
        self._u: Optional[np.ndarray] = None
        self._mean_square: Optional[np.ndarray] = None
        #: Output disturbance d (physical units), its variance and innovation mean square.
        self.d: Optional[np.ndarray] = None
        self._p_d = self._ms_d = None
        self._fresh = True
        self._n_steps = 0
        #: Channels (states, then outputs) left out at the last update, and counts per channel.
        self.gated = np.zeros(n_z, dtype=bool)
        self.n_gated = np.zeros(n_z, dtype=np.int64)
        self._gated_run = np.zeros(n_z, dtype=np.int64)
        self._repeats = np.zeros(n_z, dtype=np.int64)
        self._z_prev = np.zeros(n_z)
        self._has_prev = False
        # What the filter expected of each channel at the last update, and when its value
        # last changed (a stuck sensor on noise-free data shows only against the model).
        self._expected = np.zeros(n_z)
        self._expected_at_change = np.zeros(n_z)

    @property
    def disturbance(self) -> np.ndarray:
        """Output disturbance d(k) to add to a forecast's outputs (zeros before any sample)."""
        return np.zeros(self.n_outputs) if self.d is None else self.d.copy()

    @property
    def noise_pct(self) -> np.ndarray:
        """Estimated sensor noise sigma of every measured state and output, percent."""
        return self._noise[self._o_level:self._o_cnt].copy()

    def reset(self) -> None:
        """Forget the filter (the next update starts from the measured state)."""
        self.x = self.P = self._model = self._u = self._mean_square = None
        self.d = self._p_d = self._ms_d = None
        self._has_prev = False
        self._fresh = True
        self._gated_run[:] = 0
        self._repeats[:] = 0

    def _noise_variance(self, z: np.ndarray) -> np.ndarray:
        """R: each measured signal's noise variance from the estimate so far (floored)."""
        sigma = np.maximum(self.noise_pct, NOISE_FLOOR_PCT) / 100.0 * np.maximum(np.abs(z), 1e-12)
        return sigma * sigma

    def _update_noise(self, raw: np.ndarray, n_z: int, restart: bool) -> None:
        update_noise_level(raw, self._noise, self._o_raw, self._o_raw2, self._o_level,
                           self._o_cnt, self.n_x, self.n_x + self.n_u, n_z, restart)
        n_raw = raw.size
        self._noise[self._o_raw2:self._o_raw2 + n_raw] = self._noise[self._o_raw:self._o_raw
                                                                     + n_raw]
        self._noise[self._o_raw:self._o_raw + n_raw] = raw

    def _stuck(self, z: np.ndarray) -> np.ndarray:
        """
        Channels that repeated one value STUCK_SAMPLES times while they should move.

        They should when their noise estimate is above STUCK_NOISE_PCT, or when the filter's
        expectation of them moved by more than GATE_FLOOR of the value since the value last
        changed; and only while some other signal changes (a source that repeats every value,
        a simulation at steady state, is no stuck sensor).
        """
        stuck = np.empty(z.size, dtype=np.bool_)
        stuck_channels(z, self._z_prev, self._has_prev, self._repeats, self._expected,
                       self._expected_at_change, self._noise[self._o_level:self._o_cnt],
                       GATE_FLOOR, STUCK_SAMPLES, STUCK_NOISE_PCT, stuck)
        self._has_prev = True
        return stuck

    def update(self, model: PhysicalLPVModel, x_meas, u, y_meas,
               restart: bool = False) -> np.ndarray:
        """
        Return x(k|k) from the model of sample k and the measured x(k), u(k), y(k).

        ``restart`` (a gap or a new stream before this sample) starts again from x(k).
        """
        x_meas = as_array('x_meas', x_meas, self.n_x)
        u = as_array('u', u, self.n_u)
        y_meas = as_array('y_meas', y_meas, self.n_outputs)
        n_z = self.n_x + self.n_outputs
        if model.C.shape != (n_z, self.n_x) or model.A.shape != (self.n_x, self.n_x):
            raise InputError(f'model has A {model.A.shape}, C {model.C.shape}; the observer '
                             f'needs A ({self.n_x}, {self.n_x}), C ({n_z}, {self.n_x})')
        z = np.concatenate((x_meas, y_meas))
        r0 = self._noise_variance(z)
        gated = self._stuck(z) if self.gate_sigma > 0.0 else np.zeros(n_z, dtype=bool)
        exempt = self._gated_run >= GATE_RELEASE_SAMPLES
        gated &= ~exempt
        restart = restart or self._fresh
        if restart or self.x is None:
            estimate = None
        elif self._noise[self._o_cnt + C_NOISE_N] < 1:
            estimate = self._diffuse(x_meas)
        else:
            estimate = self._filter(model, z, u, r0, gated, exempt)
        fresh = estimate is None
        if fresh:
            if self.x is not None:
                self.n_restarts += 1
            estimate = x_meas.copy()
            self._n_steps = 0
            self.P = np.diag(r0[:self.n_x])
            self._mean_square = r0.copy()
            gated[:] = False
        # A gated sample's differences are no noise sample: the estimator's run starts again.
        self._update_noise(np.concatenate((x_meas, u, y_meas)), n_z, restart or gated.any())
        self._fresh = False
        self._gated_run = np.where(gated, self._gated_run + 1, 0)
        self.n_gated += gated
        self.gated = gated
        self.x = estimate
        self._model, self._u = model, u
        n_x = self.n_x
        expected = model.C[n_x:] @ estimate + model.D[n_x:] @ u + model.g[n_x:]
        self._expected = np.concatenate((estimate, expected))
        residual = y_meas - expected
        self._update_disturbance(residual, r0[n_x:], fresh, gated[n_x:])
        self._n_steps += 0 if fresh else 1
        self.n_updates += 1
        return estimate.copy()

    def _update_disturbance(self, residual, r0, fresh: bool, gated) -> None:
        """Scalar random-walk filter of each output's disturbance, walk variance matched."""
        if not fresh and disturbance_step(residual, r0, self.d, self._p_d, self._ms_d,
                                          1.0 / self.disturbance_samples,
                                          self.process_floor ** 2, gated):
            return
        self.d = np.where(np.isfinite(residual), residual, 0.0)
        self._p_d, self._ms_d = r0.copy(), r0.copy()

    def _diffuse(self, x_meas: np.ndarray) -> Optional[np.ndarray]:
        """
        Return x(k|k) while no noise level is known yet (the first two samples after a start).

        The filter's gain needs R; until the second differences give one, the estimate is the
        one that does not depend on it: a diffuse prior without process noise, whose gain on
        the measured state is 1/n after n samples (on the persistence prior, the running mean
        of the measured states). None (a restart) if the result is not finite.
        """
        prev = self._model
        prior = prev.A @ self.x + prev.B @ self._u + prev.f
        estimate = prior + (x_meas - prior) / (self._n_steps + 2)
        return estimate if np.all(np.isfinite(estimate)) else None

    def _filter(self, model: PhysicalLPVModel, z, u, r0, gated, exempt) -> Optional[np.ndarray]:
        """Return x(k|k) (``gated`` updated in place), or None when the step fails."""
        prev = self._model
        x_new = np.empty(self.n_x)
        p_new = np.empty((self.n_x, self.n_x))
        arrays = [np.ascontiguousarray(v, dtype=np.float64) for v in (
            prev.A, prev.B, prev.f, model.C, model.D, model.g)]
        if not state_step(*arrays, self.x, self.P, self._u, u, z, r0, self._mean_square,
                          1.0 / self.matching_samples, self.process_floor ** 2,
                          self.gate_sigma, GATE_FLOOR, exempt, gated, x_new, p_new):
            return None
        self.P = p_new
        return x_new
