# Overlay of identifier.yaml: the load power per engine (the sample's load_kw) as a second
# input of the model, a measured disturbance for the MPC (docs/mpc.md, "The load as an input
# of the identified model"). Given after identifier.yaml:
#   ros2 run lpv_ident identifier --ros-args --params-file <share>/config/identifier.yaml \
#     --params-file <share>/config/identifier_load_input.yaml
# The same settings as lpv_ident.mpc.closed_loop.with_load_input (a test keeps them equal).
/**/identifier:
  ros__parameters:
    input_names: [wf_kgps, load_kw]
    hidden_per_group: [2, 2, 2, 2]      # the load's group the fuel's size
    # ranges in the order ng, np, wf, load (kW: 0-4000 m, hover to 40 m/s, margin), p3, t44
    range_min: [80.0, 95.0, 0.01, 300.0, 400.0, 600.0]
    range_max: [100.0, 105.0, 0.08, 900.0, 1400.0, 1000.0]
    # With the rotor's speed-dependent load an input, np's mode is the power turbine's own
    # near-integrator: radius 1 is physical, not a divergence.
    max_spectral_radius: 1.01
