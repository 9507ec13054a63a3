# Engine simulator node settings besides the simulator ones of config/engine_simulator.yaml
# (give both: --params-file config/engine_simulator.yaml --params-file this file).
/**/engine_simulator:
  ros__parameters:
    speed_up: 1.0               # simulated seconds per wall-clock second
    publish_clock: false        # publish /clock (for use_sim_time in the other nodes)
    publish_signals: true       # each signal also on signals/<name> (std_msgs/Float64)
    sample_durability: volatile   # 'transient_local' keeps the last 1000 samples for late joiners
    wait_for_subscribers: 0     # start when this many subscriptions match 'sample'
    exit_when_done: false       # exit once the scenario / duration_s ends
    fuel_command_timeout_s: 0.5   # external mode: governor takes over without commands
    diagnostics_period_s: 1.0
