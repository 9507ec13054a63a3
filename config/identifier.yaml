# MLOS-ELM identifier parameters (ros2 run lpv_ident identifier --ros-args --params-file ...).
# Also read by the offline tools through lpv_ident.IdentifierConfig.from_yaml. Every field is
# documented in docs/identifier.md; the values below were chosen on the project's own tuning
# flights (docs/evaluation.md, "Tuning"), never on the paper's Table 1 cases.
/**/identifier:
  ros__parameters:
    # Signals: x = states, u = inputs, y = [x, outputs]; alpha = scheduling_name (paper Eq. 3).
    state_names: [ng_pct, np_pct]
    input_names: [wf_kgps]
    output_names: [p3_kpa, t44_k]
    scheduling_name: ng_pct
    # 'product' = the mode for measured data (bias group, persistence prior, directional
    # forgetting, prefilter, sensor-fault gating, model health); 'paper' = Eqs. 10-17 exactly
    # (then give the off-centre paper ranges of docs/identifier.md: paper mode has no bias).
    mode: product
    # Eq. 5 ranges per signal, in the order states + inputs + outputs (physical units):
    # ng %, np %, Wf kg/s, P3 kPa, T44 K: the T700-class envelope from hover to cruise, 0-4000 m.
    range_min: [80.0, 95.0, 0.01, 400.0, 600.0]
    range_max: [100.0, 105.0, 0.08, 1400.0, 1000.0]
    # Samples beyond a range by more than this fraction of its span are rejected.
    range_margin: 0.5
    # Hidden nodes per multiplying group (one group per state and input; Remark 1), and the
    # bias group's nodes (product mode).
    hidden_per_group: [2, 2, 2]
    bias_nodes: 2
    # Hidden layer: 'mirrored' = seed-free sigmoid pairs of slope +-slope over alpha in [-1, 1];
    # 'random' = drawn from seed within +-weight_scale (paper mode always draws).
    placement: mirrored
    slope: 2.0
    seed: 0
    weight_scale: 1.0
    ridge_lambda: 1.0e-8      # Eq. 14 (paper mode)
    delta_pct: 0.005          # Eq. 15-16 threshold, in percent of the physical value
    # Product mode: persistence prior P(0) = prior_variance * I (normalized units) ...
    prior_variance: 1000.0
    # ... updated with forgetting: directional (factor forgetting), exponential (Joseph form,
    # trace cap p_trace_max), efra (gain, floor, damping) or none.
    forgetting_method: directional
    forgetting: 0.97
    efra_gain: 0.5
    efra_floor: 0.005
    efra_damping: 0.005
    p_trace_max: 1.0e+4
    p_reset: 10.0
    output_drift_variance: 2.0e-3   # random walk of the output weights per update (0 = shared P)
    # First-order prefilter on every signal before training (s; 0 = off), at its full time
    # constant when the measured noise (standard deviation, % of the value, estimated online)
    # reaches prefilter_noise_pct, shorter below (noise-free: off); 0 = fixed time constant.
    prefilter_tau_s: 0.2
    prefilter_noise_pct: 0.05
    # 'auto': least squares (ls) on noise-free data and for the first auto_iv_after trained
    # samples, then instrumental variables (iv: instruments iv_delay samples older, exponential
    # forgetting iv_forgetting), consistent under noise where ls attenuates the dynamics;
    # plain 'iv' diverges in the first seconds of a flight with 1 % noise (docs/evaluation.md).
    estimator: auto
    iv_delay: 10
    iv_forgetting: 0.9995
    auto_iv_after: 500        # estimator 'auto': least-squares samples before iv takes over
    iv_guard: 0.7             # weak instrument (gain denominator < 0.7 x ls'): ls for that update
    # Published model: 'local' linearization about the operating point, or 'frozen' Eq. 9.
    linearization: local
    # Model health: running a-priori error (time constant health_tau_s) below health_error_pct
    # (%; one value or one per output), spectral radius of A at most max_spectral_radius,
    # at least warmup_samples trained samples.
    health_tau_s: 2.0
    health_error_pct: [1.0]
    health_noise_factor: 3.0  # the limit is at least 3 x the largest measured noise sigma (%)
    max_spectral_radius: 1.0
    warmup_samples: 100
    # Sensor-fault gating: a-priori error above gate_sigma running RMS errors and above
    # gate_floor_pct %, or a signal repeating one value for stuck_samples samples (a sensor whose
    # noise was above stuck_noise_pct %, or while the model expected a move above
    # gate_floor_pct), is not trained on; after gate_release_samples gated samples in a row the
    # change is accepted (0 = never).
    gate_sigma: 8.0
    gate_floor_pct: 1.0
    stuck_samples: 50
    stuck_noise_pct: 0.01
    gate_release_samples: 500
    sample_period_s: 0.02
    backend: numba           # compiled kernels; 'numpy' = their Python execution
