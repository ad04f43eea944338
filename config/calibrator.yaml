# Default parameters of calibrator_node (ROS 2 params-file format; "/**" matches the node
# under any namespace and name). Use:
#   ros2 run gt_twin calibrator_node --ros-args -r __ns:=/unit1 --params-file config/calibrator.yaml
# Units SI, times in s, errors as fractions. See docs/calibrator.md.
/**:
  ros__parameters:
    autostart: true             # lifecycle: configure + activate at start; false: wait for ~/change_state
    # data
    bag_path: "bags"            # folder `ros2 bag record -s mcap` writes into (or one bag)
    bag_namespace: "*"          # namespace of plant/inputs + plant/measurements; "*" any
    window: 21600.0             # s of the newest plant data read (6 h)
    allow_truncated: true       # use the intact part of truncated / damaged bags
    steady_window: 60.0         # s averaged into one steady operating point
    steady_min_samples: 5       # measurements a steady window needs
    steady_tol:                 # peak-to-peak / mean limit per channel; 0 = built-in default
      T0: 0.0                   #   (inputs 0.01; T3 P3 T7 P7 0.005; n 0.001)
      P0: 0.0
      Wf: 0.0
      Ngen: 0.0
      IGV: 0.0
      T3: 0.0
      P3: 0.0
      T7: 0.0
      P7: 0.0
      n: 0.0
    min_points: 8               # steady points required, else no run
    max_points: 60              # points used at most (evenly thinned); 0 = no cap
    holdout: 0.25               # fraction held out for the acceptance test (>= 1 point)
    split: newest               # newest | interleaved | random (seeded by split_seed)
    split_seed: 0
    # objective (Eq. 14): grid = n and Wf in, T3 P3 T7 P7 Ngen compared (a unit on the grid);
    # island = the paper's speed mode, Wf and Ngen in, T3 P3 T7 P7 n compared
    mode: grid                  # grid | island
    prior: map                  # MAP prior (docs/calibration.md) in the polish | none
    # optimizer (MIDBO, then the bounded least-squares polish)
    optimizer: midbo            # midbo | dbo | de
    iters: 50
    pop: 40
    runs: 1
    seed: 0
    polish: true
    # acceptance rule: held-out F_new <= (1 - min_improvement) * F_current
    #                  and F_new <= max_holdout_error
    min_improvement: 0.05
    max_holdout_error: 0.01
    # output
    record_path: "calibration/record.yaml"   # calibration record, written atomically
    engine_config: ""           # engine YAML; "" = the installed pg9171e.yaml
    target_node: "twin_node"    # relative to this node's namespace, or absolute
    service_timeout: 5.0        # s to wait for the twin's get/set_parameters_atomically
    verify_timeout: 60.0        # s to wait until the twin's twin/correction shows the push
    period: 3600.0              # s between automatic runs; 0 = only on ~/recalibrate
    diagnostics_period: 1.0     # s between /diagnostics messages (steady clock)
    hardware_id: ""             # DiagnosticStatus.hardware_id; "" = the unit namespace
    # who may change the twin (docs/security.md)
    signing_key: ""             # Ed25519 private key (gt-twin keygen; mode 0600); "" = unsigned records
    push: parameters            # parameters (12 correction.* in one atomic set) | record (signed record -> twin's calibration_record)
    unit_id: ""                 # unit named in the record's identity; "" = the target's namespace
    # what changed since the last accepted reference (docs/calibrator.md "Diagnosis")
    diagnose: true              # after each run: the newest window against the reference -> calibrator/diagnosis
    diagnosis_window: 1800.0    # s of the newest data diagnosed
    diagnosis_min_window: 600.0 # s of data since the reference a diagnosis needs
    diagnosis_workers: 1        # processes of the candidate fits; 1 = the worker thread
