# Recorder node parameters (ros2 run lpv_ident recorder --ros-args --params-file ...).
/**/recorder:
  ros__parameters:
    # Topics to record; relative names resolve in the node's namespace.
    topics: [sample, model, forecast, forecast_error, prior_error, diagnostics]
    bag_path: ''                # empty = bags/lpv_ident_<UTC time>; never overwritten
    storage: mcap               # mcap | sqlite3
    sample_last: false          # subscribe 'sample' once every other topic is matched (0.5 s)
    discovery_period_s: 0.1     # graph check for publishers of not yet recorded topics
    flush_period_s: 0.5         # longest a message waits before it is durable (kill -9 safe)
    diagnostics_period_s: 1.0
