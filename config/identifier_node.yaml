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
