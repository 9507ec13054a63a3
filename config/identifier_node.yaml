# Identifier node settings besides the MLOS-ELM ones of config/identifier.yaml (give both:
# --params-file config/identifier.yaml --params-file config/identifier_node.yaml).
/**/identifier:
  ros__parameters:
    state_file: ''              # .npz identifier state; empty = no persistence
    load_state: true            # restore state_file at start when it exists
    save_every: 0               # also save every this many samples (0 = on exit only)
    model_history_depth: 1000   # models kept for late joiners (transient local); 1 = latest only
    publish_prior_error: true   # prior_error topic: Eq. 15 a-priori error per sample
    sample_durability: volatile   # 'transient_local' to also get a TL publisher's kept history
    diagnostics_period_s: 1.0
    # Sample order (docs/ros_interface.md): the largest step one sample may take, and how many
    # consistent samples after a larger step (or of another stream_id) move the lock onto them.
    max_index_jump: 1000
    max_stamp_jump_s: 10.0
    resync_samples: 5
