# Overlay of identifier.yaml for an identifier whose models feed an MPC that controls the
# engine (docs/mpc.md, "Identification under the MPC's feedback"). Given after identifier.yaml:
#   ros2 run lpv_ident identifier --ros-args --params-file <share>/config/identifier.yaml \
#     --params-file <share>/config/identifier_mpc.yaml
# The same settings as lpv_ident.mpc.closed_loop.for_mpc_loop (a test keeps them equal).
/**/identifier:
  ros__parameters:
    # The load power per engine (the sample's load_kw) as a second input: a measured
    # disturbance for the MPC. Under feedback the fuel follows the load, and a model of the
    # fuel alone learns the load's effect as the fuel's (an unstable NP mode).
    input_names: [wf_kgps, load_kw]
    hidden_per_group: [2, 2, 2, 2]      # the load's group the fuel's size
    # ranges in the order ng, np, wf, load (kW: 0-4000 m, hover to 40 m/s, margin), p3, t44
    range_min: [80.0, 95.0, 0.01, 300.0, 400.0, 600.0]
    range_max: [100.0, 105.0, 0.08, 900.0, 1400.0, 1000.0]
    # With the rotor's speed-dependent load an input, np's mode is the power turbine's own
    # near-integrator: radius 1 is physical, not a divergence.
    max_spectral_radius: 1.01
    # Least squares: under the MPC's feedback with sensor noise the instrumental variables
    # of 'auto' lost the loop on every tuning flight; least squares kept every model in use.
    estimator: ls
