# Predictor node parameters (ros2 run lpv_ident predictor --ros-args --params-file ...).
/**/predictor:
  ros__parameters:
    horizon: 5                  # steps ahead p of the forecast (paper Eq. 20: k+5)
    sample_period_s: 0.02       # sample period, for the points' time_from_start
    window: 2000                # samples kept to pair models, samples and forecast targets
    sample_durability: volatile   # 'transient_local' to also get a TL publisher's kept history
    diagnostics_period_s: 1.0
