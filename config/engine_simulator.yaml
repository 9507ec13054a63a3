# Engine simulator defaults (lpv_ident.engine.simulator.SimulatorConfig); see docs/simulator.md.
/**/engine_simulator:
  ros__parameters:
    sample_period_s: 0.02          # output sample period, s (paper: 20 ms)
    internal_dt_s: 0.01            # integration frame, s (TM-100991 frame); divides the sample
    integrator: ab2                # ab2 (1 gas-path solution/frame) | heun2 (2) | engine_step (3)
    map_check_every: 10            # component-map range check every N samples (0 = never)
    scenario: figure3              # figure3 | fuel_steps | path to a CSV/YAML profile
    altitude_m: 0.0                # figure3 / fuel_steps altitude, m (0-11000)
    peak_speed_mps: 30.0           # figure3 hold speed, m/s
    delta_t_k: 0.0                 # ISA temperature offset, K
    inlet_recovery: 1.0            # inlet total-pressure recovery (TM-100991 Eqs. 1-2: 1.0)
    duration_s: 0.0                # 0 = until the scenario ends
    mode: governor                 # governor | open_loop | external
    n_engines: 2                   # engines sharing the rotor load
    gross_mass_kg: 6500.0          # helicopter mass, kg (14,330 lb), see docs/simulator.md
    omega_response: fixed_collective   # load vs NP: fixed_collective | constant_thrust
    noise: false                   # measurement noise on the *_meas outputs
    noise_magnitude: 0.002         # bound of the uniform relative noise (0.2 %)
    governor_noise: false          # the same noise on the governor's own sensors
    seed: 0                        # noise seed
    heat_sink: true                # station 4.1 heat-sink model (TM-100991 Eqs. 48-53)
    fuel_step_ratios: [1.0, 1.1, 1.0]     # fuel_steps: multiples of the trim fuel flow
    fuel_step_times_s: [0.0, 2.0, 12.0]   # fuel_steps: start of each level, s
    fuel_step_duration_s: 22.0     # fuel_steps: length, s
    fuel_step_speed_mps: 0.0       # fuel_steps: forward speed, m/s
    vehicle_accel_tau_s: 1.25      # vehicle acceleration/climb-rate response delay, s (0 = profile steps)
    np_overspeed_pct: 120.0        # overspeed event thresholds
    ng_overspeed_pct: 105.0
    t45_limit_k: 1113.3333333333333    # over-temperature event: T45REF = 2004 R (Table C.1)
