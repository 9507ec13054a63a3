# LTV-MPC of np on the published LPV model (lpv_ident.mpc.ltv_mpc.MPCConfig + node settings).
# ros2 run lpv_ident mpc_controller --ros-args --params-file config/mpc_controller.yaml
/**/mpc_controller:
  ros__parameters:
    # --- controller (MPCConfig) ---
    horizon: 20                    # prediction/control horizon N, samples
    sample_period_s: 0.02          # sample period of the engine data, s
    input_delay_samples: 1         # a command sent after sample k is the fuel flow of k+1
    np_ref_pct: 100.0              # np set point, %
    q_np: 1.0                      # weight per %^2 of np error
    terminal_weight: 50.0          # multiplier of q_np on the last step (slow np mode)
    r_du: 1.0e-3                   # weight per (g/s)^2 of fuel-flow move
    wf_min_kgps: 0.012             # fuel-flow limits, kg/s
    wf_max_kgps: 0.0989            #   (WFMAX = 785 lbm/hr, TM-100991 Table C.1)
    wf_rate_max_kgps_per_s: 0.5    # largest fuel-flow slew, kg/s per s
    ng_max_pct: 102.0              # soft output limits on the prediction
    p3_max_kpa: 1500.0
    t44_max_k: 1113.3333333333333  # T45REF = 2004 R (TM-100991 Table C.1)
    rho_lin: 100.0                 # slack penalty per % of a limit (linear)
    rho_quad: 100.0                # slack penalty per %^2 of a limit (quadratic)
    disturbance_gain: 1.0          # filter gain of the np disturbance estimate (load torque)
    ng_disturbance_gain: 0.0       # filter gain of the ng disturbance estimate (0 = none)
    output_disturbance_gain: 0.3   # filter gain of the output disturbance estimate (P3, T44)
    max_spectral_radius: 1.05      # refuse models with rho(A) above this
    check_gain_signs: true         # refuse models whose fuel -> ng/np step response is <= 0
    use_model_health: true         # refuse models the identifier marks as not valid (product mode)
    model_timeout_s: 0.2           # fallback when the latest model is older than this
    release_after_s: 0.2           # fallback longer than this: stop commanding (governor)
    eps_abs: 0.001                 # OSQP tolerances and step size
    eps_rel: 0.001
    osqp_rho: 0.1
    max_iter: 4000
    input_source: command          # fuel flow being applied: own last command, or 'measured'
    input_mismatch_pct: 2.0        #   unless the measured one is further off than this, %
    state_estimate: filtered       # prediction start: 'filtered' (Kalman, any sensor) or 'measured' ng, np
    load_inertia_kgm2: 0.0         # > 0: the sample's load_kw is a measured disturbance of np;
                                   #   the simulator's UH-60A-class rotor: 0.781 per engine
    np_rated_rpm: 20900.0          #   power-turbine speed at 100 % np (T700)
    # --- node ---
    diagnostics_period_s: 1.0      # period of the diagnostics message, s
