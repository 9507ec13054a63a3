# A fleet for run_pipeline --fleet config/fleet.yaml (lpv_ident.ros.fleet.FleetSpec).
# Not a ROS params file: the runner turns it into the parameters of the multi-engine nodes
# (fleet_simulator: engines + one <engine>.<field> per engine setting; docs/fleet.md).
fleet:
  # Engines: a number (engine01 ... engineNN) or a list; each entry has a namespace (relative to
  # the runner's --namespace, or absolute) and any SimulatorConfig field of its own
  # (config/engine_simulator.yaml lists them).
  engines:
    - namespace: engine01            # left engine of aircraft 1: hover at sea level
      altitude_m: 0.0
      seed: 1
    - namespace: engine02            # right engine of aircraft 1: the same flight, its own noise
      altitude_m: 0.0
      seed: 2
    - namespace: engine03            # a hot day at 2000 m
      altitude_m: 2000.0
      delta_t_k: 10.0
      seed: 3
    - namespace: engine04            # a heavy aircraft at 4000 m, faster cruise
      altitude_m: 4000.0
      gross_mass_kg: 6500.0
      peak_speed_mps: 40.0
      seed: 4
  # Settings of every engine (the command line's --scenario, --noise, --duration come first,
  # these override them, each engine's own values override both).
  defaults:
    scenario: figure3
    noise: true
  # false: an engine's unset fields come from the defaults; true: its altitude, peak speed,
  # ISA offset, mass and seed follow lpv_ident.ros.fleet.spread (engine i of N across the
  # 0-4000 m envelope), as for run_pipeline --engines N.
  spread: false
