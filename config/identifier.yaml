# MLOS-ELM identifier parameters (ros2 run lpv_ident identifier --ros-args --params-file ...).
# Also read by the offline tools through lpv_ident.identification.config.IdentifierConfig.from_yaml.
/**/identifier:
  ros__parameters:
    # Signals: x = states, u = inputs, y = [x, outputs]; alpha = scheduling_name (paper Eq. 3).
    state_names: [ng_pct, np_pct]
    input_names: [wf_kgps]
    output_names: [p3_kpa, t44_k]
    scheduling_name: ng_pct
    # Eq. 5 ranges per signal, in the order states + inputs + outputs (physical units):
    # ng %, np %, Wf kg/s, P3 kPa, T44 K. They cover the simulator's Figure 3 scenario from
    # 0 to 4000 m. np's range is deliberately off-centre (100 % -> 0.6): MLOS-ELM has no bias
    # term, and a state held near a normalized 0 could not carry the outputs' offsets
    # (see docs/identifier.md, "Choosing the normalization ranges").
    range_min: [85.0, 98.0, 0.02, 650.0, 720.0]
    range_max: [95.0, 100.5, 0.056, 1200.0, 900.0]
    # Samples beyond a range by more than this fraction of its span are rejected.
    range_margin: 0.5
    # Hidden nodes per multiplying group (one group per state and input; Remark 1).
    hidden_per_group: [2, 2, 2]
    seed: 0
    weight_scale: 1.0
    ridge_lambda: 1.0e-8      # Eq. 14
    delta_pct: 0.005          # Eq. 15-16 threshold, in percent of the physical value
    # 'paper' = Eqs. 13-17 exactly; 'robust' = forgetting, Joseph form, trace cap, reset.
    mode: paper
    forgetting: 1.0
    p_trace_max: 1.0e+10
    p_reset: 1.0e+4
    sample_period_s: 0.02
    backend: numba           # compiled kernels; 'numpy' = the reference implementation
