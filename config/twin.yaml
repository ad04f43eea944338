# Default parameters of twin_node (ROS 2 params-file format; "/**" matches the node under
# any namespace and name). Use:
#   ros2 run gt_twin twin_node --ros-args -r __ns:=/unit1 --params-file config/twin.yaml
# Units SI. See docs/twin.md for what each parameter does.
/**:
  ros__parameters:
    autostart: true           # lifecycle: configure + activate at start; false: wait for ~/change_state
    model: icv                # icv (inter-component volumes) | cmf (component matching flow)
    mode: grid                # grid: measured n in, Ngen simulated | island (the paper's): Ngen in, n out
    engine_config: ""         # engine YAML; "" = the installed pg9171e.yaml
    # dstep, J, V4, V42 default to the engine config's `dynamics:` (0.01 s, 3915 kg m2,
    # 100 m3, 1000 m3); uncomment to override:
    # dstep: 0.01
    # J: 3915.0
    # V4: 100.0
    # V42: 1000.0
    calibration_file: ""      # factors YAML / calibration record; "" = default factors
    # correction.<factor> (Com_pi Com_W Com_eta Gt_pi Gt_W Gt_eta K24 K3 Cb CGZ eta_b
    # eta_s) default to calibration_file's values; set here only to override them.
    stale_timeout: 2.0        # s of wall time without a valid input -> model status STALE
    settle_time: 5.0          # s of plant time after a (re)trim / factor change, detectors paused
    max_gap: 5.0              # s; a larger forward jump of the input stamps re-trims
    factor_ramp: 2.0          # s of plant time over which new correction factors blend in
    history: 3000             # twin samples kept for late measurements (60 s at 50 Hz)
    queue: 1000               # measurements waiting for the model
    diagnostics_period: 1.0   # s between /diagnostics messages
    hardware_id: ""           # "" = the namespace (e.g. unit1)
    # who may change the twin (docs/security.md; README "Deployment")
    factor_source: parameters # parameters (lab) | signed_records (plant network: only signed records)
    trusted_public_key: ""    # "ed25519:<base64>" of the calibrator's key (gt-twin keygen)
    unit_id: ""               # unit a record must name; "" = the namespace (e.g. unit1)
    allowed_publishers: [""]  # node names allowed on plant/*, e.g. ["/unit1/plant_bridge"]; [""] = any
    detector:                 # residual detectors, thresholds in learned noise sigmas
      method: ewma            # ewma | cusum
      learn_samples: 600      # healthy window (60 s at 10 Hz)
      ewma_lambda: 0.02
      ewma_clip: 20.0         # EWMA: standardised residual clipped at +-20 sigma (spikes)
      warn_sigma: 5.0
      error_sigma: 10.0
      cusum_k: 0.5
      cusum_warn: 15.0
      cusum_error: 40.0
      clear_fraction: 0.5     # hysteresis: clear below this fraction of the threshold ...
      clear_samples: 50       # ... for this many consecutive samples
      min_sigma: 1.0e-06
