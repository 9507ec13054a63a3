# Predictor node parameters (ros2 run lpv_ident predictor --ros-args --params-file ...).
/**/predictor:
  ros__parameters:
    horizon: 5                  # steps ahead p of the forecast (paper Eq. 20: k+5)
    sample_period_s: 0.02       # sample period, for the points' time_from_start
    window: 2000                # samples kept to pair models, samples and forecast targets
    # Forecast start: 'filtered' (Kalman filter on the identified models, every measured
    # signal, plus an output disturbance; noise-free states pass unchanged) or 'measured'
    # (paper Eq. 20).
    start_state: filtered
    observer_matching_samples: 100     # state innovation averaging window (covariance matching)
    observer_process_floor: 0.1        # smallest model error / sensor noise sigma
    observer_disturbance_samples: 25   # output disturbance innovation averaging window
    # false: no forecast from a model the identifier marked not valid (counted as
    # loss.models_dropped.invalid), so forecast / forecast_error hold trusted models only
    forecast_invalid_models: true
    sample_durability: volatile   # 'transient_local' to also get a TL publisher's kept history
    diagnostics_period_s: 1.0
    # Sample order: the same rules and bounds as the identifier's (config/identifier_node.yaml).
    max_index_jump: 1000
    max_stamp_jump_s: 10.0
    resync_samples: 5
