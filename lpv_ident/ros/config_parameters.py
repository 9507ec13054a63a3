"""
What ``ros2 param describe`` says about the configuration fields that nodes take as parameters.

The identifier, the engine simulator and the MPC controller declare one parameter per field
of their configuration dataclass (:func:`lpv_ident.ros.parameters.config_specs`); these tables
give each field its meaning, unit and allowed values (mirroring the dataclass's own
validation, which stays the judge). A field missing here is still declared, with a generic
description. The MLOS-ELM fields are read-only after start (the identifier's configuration is
fixed for its life and saved with its state); of the simulator's, only ``mode`` is live.
"""

from lpv_ident.engine.atmosphere import DELTA_T_RANGE_K, RECOVERY_RANGE
from lpv_ident.engine.rotor_load import OMEGA_RESPONSES
from lpv_ident.engine.scenario import TAU_RANGE_S
from lpv_ident.engine.simulator import INTEGRATORS, MODES as SIMULATOR_MODES
from lpv_ident.identification.config import (BACKENDS, ESTIMATORS, FORGETTING_METHODS,
                                             LINEARIZATIONS, MODES as IDENTIFIER_MODES,
                                             PLACEMENTS)
from lpv_ident.mpc.ltv_mpc import INPUT_SOURCES, STATE_ESTIMATES
from lpv_ident.ros.parameters import FieldDoc

#: lpv_ident.identification.config.IdentifierConfig
IDENTIFIER_FIELDS = {
    'state_names': FieldDoc('Names of the states x in the sample message (paper Eq. 3).'),
    'input_names': FieldDoc('Names of the inputs u in the sample message.'),
    'output_names': FieldDoc('Names of the outputs besides the states; y = [x, outputs].'),
    'scheduling_name': FieldDoc('The scheduling variable alpha, one of the states or inputs '
                                '(paper Remark 2).', constraint='a state or input name'),
    'range_min': FieldDoc('Eq. 5 range minimum of every signal, states + inputs + outputs, '
                          'physical units (% , kg/s, kPa, K).',
                          constraint='one entry per signal, each below range_max'),
    'range_max': FieldDoc('Eq. 5 range maximum of every signal, states + inputs + outputs, '
                          'physical units.', constraint='one entry per signal'),
    'range_margin': FieldDoc('Samples beyond a range by more than this fraction of its span '
                             'are rejected (fraction, 0.5 = half a span).', low=0.0),
    'hidden_per_group': FieldDoc('Hidden nodes of each multiplying group, one group per state '
                                 'and input (paper Remark 1).',
                                 constraint='one entry >= 1 per state and input'),
    'seed': FieldDoc('Seed of the random hidden-layer weights W, b (integer).', low=0),
    'weight_scale': FieldDoc('Scale of the random hidden-layer weights (dimensionless).',
                             above=0.0),
    'ridge_lambda': FieldDoc('Ridge term of the initial least-squares fit (Eq. 14, '
                             'dimensionless).', above=0.0),
    'delta_pct': FieldDoc('Update threshold of Eqs. 15-16 in percent of the physical value: '
                          'the weights are kept while every relative a-priori error is '
                          'below it.', low=0.0),
    'mode': FieldDoc("'product' (default) is the mode for measured data: bias group, "
                     'persistence prior, forgetting, prefilter, sensor-fault gating and model '
                     "health (docs/identifier.md); 'paper' runs Eqs. 10-17 exactly.",
                     choices=IDENTIFIER_MODES),
    'bias_nodes': FieldDoc('Product mode: hidden nodes of the bias group, which multiplies a '
                           'constant 1 and gives the affine offsets f, g.', low=0, high=64),
    'placement': FieldDoc("Product mode hidden layer: 'mirrored' (seed-free sigmoid pairs of "
                          "slope +-slope spread over alpha) or 'random' (drawn from seed).",
                          choices=PLACEMENTS),
    'slope': FieldDoc('Product mode, mirrored placement: sigmoid slope over the normalized '
                      'alpha (dimensionless).', above=0.0),
    'prior_variance': FieldDoc('Product mode: P(0) = prior_variance * I around the persistence '
                               'prior A = I, B = C = D = 0 (normalized units).', above=0.0),
    'forgetting_method': FieldDoc("Product mode covariance update: 'directional' (Bittanti, "
                                  "Bolzern & Campi 1990), 'exponential' (Joseph form, trace "
                                  "cap p_trace_max), 'efra' (Salgado, Goodwin & Middleton "
                                  "1988) or 'none'.", choices=FORGETTING_METHODS),
    'forgetting': FieldDoc('Forgetting factor of the directional and exponential methods '
                           '(1 = none).', above=0.0, high=1.0),
    'efra_gain': FieldDoc('EFRA gain alpha (forgetting_method efra).', above=0.0, high=1.0),
    'efra_floor': FieldDoc('EFRA covariance floor beta (forgetting_method efra).', low=0.0),
    'efra_damping': FieldDoc('EFRA damping delta (forgetting_method efra).', low=0.0),
    'p_trace_max': FieldDoc('Exponential forgetting: cap on the trace of the covariance P.',
                            above=0.0),
    'p_reset': FieldDoc('P is reset to p_reset * I when it stops being positive definite.',
                        above=0.0),
    'output_drift_variance': FieldDoc('Product mode: the output equation has a covariance of '
                                      'its own, increased by output_drift_variance * I per '
                                      'update (a random walk of its weights, Ljung & '
                                      'Gunnarsson 1990; normalized units); 0 = one covariance '
                                      'for both equations.', low=0.0, high=1.0),
    'prefilter_tau_s': FieldDoc('Product mode: time constant of the first-order prefilter on '
                                'every signal before training, s (0 = off); with '
                                'prefilter_noise_pct the full value at that noise.', low=0.0),
    'prefilter_noise_pct': FieldDoc('Product mode: measured sensor noise (standard deviation, '
                                    '% of the value) at and above which the prefilter has '
                                    'its full time constant; below, the time constant '
                                    'shrinks with the noise (noise-free data: no filter); '
                                    '0 = fixed time constant.', low=0.0),
    'estimator': FieldDoc("Product mode: 'ls' (recursive least squares), 'iv' "
                          '(instrumental variables, regressors iv_delay samples older as '
                          "instruments) or 'auto' (iv on data whose measured noise is at or "
                          'above prefilter_noise_pct, after auto_iv_after samples of ls; ls '
                          'otherwise).', choices=ESTIMATORS),
    'auto_iv_after': FieldDoc("estimator 'auto': trained samples of least squares before the "
                              'instrumental variables take over.', low=0),
    'iv_delay': FieldDoc('Instrumental variables: delay of the instruments, samples.', low=1,
                         high=1000),
    'iv_forgetting': FieldDoc('Instrumental variables: exponential forgetting factor.',
                              above=0.0, high=1.0),
    'iv_guard': FieldDoc('Instrumental variables: an update whose gain denominator is below '
                         "iv_guard times least squares' (a weak instrument) is done as least "
                         'squares; 0 = never.', low=0.0, high=1.0),
    'linearization': FieldDoc("Product mode published model: 'local' (first-order expansion "
                              "of the identified map about the operating point) or 'frozen' "
                              '(Eq. 9 at alpha).', choices=LINEARIZATIONS),
    'health_tau_s': FieldDoc('Model health: time constant of the running a-priori error, s.',
                             above=0.0),
    'health_error_pct': FieldDoc('Model health: the running a-priori error must stay below '
                                 'this, % (one value for all outputs or one per output).',
                                 low=0.0, constraint='1 entry or one per output'),
    'health_noise_factor': FieldDoc('Model health: the error limit is at least this many times '
                                    'the largest measured noise standard deviation (0 = '
                                    'health_error_pct alone).', low=0.0),
    'max_spectral_radius': FieldDoc('Model health: largest spectral radius of A of a valid '
                                    'model.', above=0.0),
    'warmup_samples': FieldDoc('Model health: trained samples before a model can be valid.',
                               low=0),
    'gate_sigma': FieldDoc('Sensor-fault gating: an a-priori error above this many running '
                           'RMS errors (and above gate_floor_pct) is not trained on.',
                           low=0.0),
    'gate_floor_pct': FieldDoc('Sensor-fault gating: errors below this, %, are never gated.',
                               low=0.0),
    'stuck_samples': FieldDoc('Sensor-fault gating: a signal repeating one value this many '
                              'samples is stuck (0 = no stuck detection).', low=0),
    'stuck_noise_pct': FieldDoc('Sensor-fault gating: a repeated value counts as stuck when '
                                'the signal noise had been above this, %.', low=0.0),
    'gate_release_samples': FieldDoc('Sensor-fault gating: after this many gated samples in a '
                                     'row the change is accepted (0 = never).', low=0),
    'sample_period_s': FieldDoc('Sample period of the data, s (model time base when samples '
                                'carry no stamp).', above=0.0),
    'backend': FieldDoc("Per-sample kernels: 'numba' (compiled) or 'numpy' (the reference "
                        'implementation).', choices=BACKENDS),
}

#: lpv_ident.engine.simulator.SimulatorConfig
SIMULATOR_FIELDS = {
    'sample_period_s': FieldDoc('Output sample period, s (paper: 0.02).', low=1e-3, high=1.0),
    'internal_dt_s': FieldDoc('Integration frame, s (TM-100991: 0.01).', low=1e-4, high=1.0,
                              constraint='divides sample_period_s'),
    'scenario': FieldDoc("Flight: 'figure3', 'fuel_steps' or the path of a CSV/YAML profile.",
                         constraint="'figure3', 'fuel_steps' or an existing file"),
    'altitude_m': FieldDoc('Altitude of the figure3 / fuel_steps flights, m.', low=0.0,
                           high=11000.0),
    'peak_speed_mps': FieldDoc('Hold speed of the figure3 flight, m/s.', low=0.0, high=100.0),
    'delta_t_k': FieldDoc('ISA temperature offset, K.', low=DELTA_T_RANGE_K[0],
                          high=DELTA_T_RANGE_K[1]),
    'inlet_recovery': FieldDoc('Inlet total-pressure recovery (TM-100991 Eqs. 1-2: 1.0).',
                               low=RECOVERY_RANGE[0], high=RECOVERY_RANGE[1]),
    'duration_s': FieldDoc('Simulated seconds to run; 0 = until the scenario ends.',
                           low=0.0, high=1e6),
    'mode': FieldDoc("Fuel flow source: governor, open_loop (the scenario's wf_kgps) or "
                     'external (fuel_command topic); bumpless when changed.',
                     choices=SIMULATOR_MODES),
    'n_engines': FieldDoc('Engines sharing the rotor load.', low=1, high=4),
    'gross_mass_kg': FieldDoc('Helicopter gross mass, kg.', low=3000.0, high=11000.0),
    'omega_response': FieldDoc('Rotor load versus np: fixed_collective or constant_thrust.',
                               choices=OMEGA_RESPONSES),
    'noise': FieldDoc('Measurement noise on the published signals.'),
    'noise_magnitude': FieldDoc('Bound of the uniform relative noise (0.002 = 0.2 %).',
                                low=0.0, high=0.1),
    'seed': FieldDoc('Seed of the measurement noise (integer).', low=0),
    'governor_noise': FieldDoc("Also put the noise on the governor's own NP, NG, PS3 and T4.5 "
                               'sensors (the control loop sees what the identifier sees).'),
    'heat_sink': FieldDoc('Station 4.1 heat-sink model (TM-100991 Eqs. 48-53).'),
    'fuel_step_ratios': FieldDoc('fuel_steps flight: fuel flow levels as multiples of the '
                                 'trim fuel flow.', low=0.0, high=3.0,
                                 constraint='as many as fuel_step_times_s'),
    'fuel_step_times_s': FieldDoc('fuel_steps flight: start of each level, s.'),
    'fuel_step_duration_s': FieldDoc('fuel_steps flight: length, s.', above=0.0, high=1e6),
    'fuel_step_speed_mps': FieldDoc('fuel_steps flight: forward speed, m/s.', low=0.0,
                                    high=100.0),
    'vehicle_accel_tau_s': FieldDoc("Delay of the vehicle's acceleration and climb-rate "
                                    "response to the profile, s (0 = the profile's steps).",
                                    low=TAU_RANGE_S[0], high=TAU_RANGE_S[1]),
    'np_overspeed_pct': FieldDoc('np overspeed event threshold, %.', low=100.0, high=150.0),
    'ng_overspeed_pct': FieldDoc('ng overspeed event threshold, %.', low=90.0, high=120.0),
    't45_limit_k': FieldDoc('Over-temperature event threshold on T4.5, K.', low=800.0,
                            high=1500.0),
    'integrator': FieldDoc('Gas-path integrator: ab2, heun2 or engine_step.',
                           choices=INTEGRATORS),
    'map_check_every': FieldDoc('Component-map range check every this many samples '
                                '(0 = never).', low=0, high=1000),
}

#: lpv_ident.mpc.ltv_mpc.MPCConfig
MPC_FIELDS = {
    'horizon': FieldDoc('Prediction and control horizon N, samples.', low=2, high=200),
    'sample_period_s': FieldDoc('Sample period of the engine data, s.', above=1e-4, high=10.0),
    'input_delay_samples': FieldDoc('Samples between a command and the fuel flow it sets.',
                                    low=0, high=1),
    'np_ref_pct': FieldDoc('np set point, %.', low=50.0, high=120.0),
    'q_np': FieldDoc('Weight per %^2 of np error.', above=0.0, high=1e12),
    'terminal_weight': FieldDoc('Multiplier of q_np on the last step.', low=1.0, high=1e6),
    'r_du': FieldDoc('Weight per (g/s)^2 of fuel-flow move.', above=0.0, high=1e12),
    'wf_min_kgps': FieldDoc('Lowest fuel flow, kg/s.', low=0.0, high=0.2),
    'wf_max_kgps': FieldDoc('Highest fuel flow, kg/s.', high=0.2, constraint='> wf_min_kgps'),
    'wf_rate_max_kgps_per_s': FieldDoc('Largest fuel-flow slew, kg/s per s.', above=0.0,
                                       high=100.0),
    'ng_max_pct': FieldDoc('Soft limit on the predicted ng, %.', low=50.0, high=130.0),
    'p3_max_kpa': FieldDoc('Soft limit on the predicted P3, kPa.', low=100.0, high=5000.0),
    't44_max_k': FieldDoc('Soft limit on the predicted T44, K.', low=300.0, high=2000.0),
    'rho_lin': FieldDoc('Slack penalty per % of a soft-limit excess.', above=0.0, high=1e12),
    'rho_quad': FieldDoc('Slack penalty per %^2 of a soft-limit excess.', above=0.0,
                         high=1e12),
    'disturbance_gain': FieldDoc('Filter gain of the np disturbance estimate (load torque).',
                                 low=0.0, high=1.0),
    'ng_disturbance_gain': FieldDoc('Filter gain of the ng disturbance estimate (0 = none).',
                                    low=0.0, high=1.0),
    'output_disturbance_gain': FieldDoc('Filter gain of the P3/T44 disturbance estimate.',
                                        low=0.0, high=1.0),
    'max_spectral_radius': FieldDoc('Models with a spectral radius of A above this are '
                                    'refused.', low=0.5, high=2.0),
    'use_model_health': FieldDoc('Refuse models the identifier marks as not valid (product '
                                 "mode model health); status 'untrusted_model'."),
    'check_gain_signs': FieldDoc('Refuse models whose fuel -> ng/np step response is <= 0.'),
    'model_timeout_s': FieldDoc('Fallback when the latest model is older than this, s of '
                                'sample time.', above=0.0, high=1e6),
    'release_after_s': FieldDoc('After this long in fallback the controller stops '
                                'commanding (the governor takes over), s.', low=0.0,
                                high=1e6),
    'eps_abs': FieldDoc('OSQP absolute tolerance.', above=0.0, high=1e12),
    'eps_rel': FieldDoc('OSQP relative tolerance.', above=0.0, high=1e12),
    'osqp_rho': FieldDoc('OSQP ADMM step size.', above=0.0, high=1e12),
    'max_iter': FieldDoc('OSQP iteration limit.', low=10, high=100000),
    'input_source': FieldDoc("Fuel flow being applied: 'command' (the controller's own last "
                             "command; the measured one after a release) or 'measured' (the "
                             'fuel-flow sensor, whose noise then enters every command).',
                             choices=INPUT_SOURCES),
    'input_mismatch_pct': FieldDoc("input_source 'command': a measured fuel flow further than "
                                   'this from the last command (percent of it) is used instead '
                                   '(the plant is not following the commands).', low=0.0,
                                   high=100.0),
    'state_estimate': FieldDoc("Start of the prediction: 'filtered' (a Kalman filter of the "
                               "state on the model, for noisy sensors) or 'measured' ng, np.",
                               choices=STATE_ESTIMATES),
    'load_inertia_kgm2': FieldDoc('Rotor and drive-train inertia per engine reflected to the '
                                  "power-turbine shaft, kg m^2: the sample's load_kw then "
                                  "enters np's prediction as a measured disturbance; 0 = off.",
                                  low=0.0, high=1e4),
    'np_rated_rpm': FieldDoc("Power-turbine speed at 100 % np, rpm (the load's effect on np).",
                             low=100.0, high=1e6),
}
