# stiffness_estimator: Cartesian stiffness of the end effector from F/T and pose (method.md 16-21).
# ros2 run vsa_ros stiffness_estimator --ros-args --params-file config/stiffness_estimator.param.yaml
# All parameters are read-only (set at start).
/**:  # every node started with this file, whatever its name or namespace
  ros__parameters:
    frame_id: base_link           # frame of estimated_stiffness and the ellipse markers
    pairing_tolerance: 0.002      # largest stamp difference of a paired wrench and pose [s]
    stale_timeout: 1.0            # [s] drop stamps this much older than the newest admitted one,
                                  # or this much ahead of the node's clock
    window: 1000                  # newest samples used; 0 = no count limit
    forgetting: 1.0               # exponential forgetting per sample in (0, 1]; 1 = none
    max_age: 0.0                  # [s] forget samples this much older than the newest; 0 = keep
    min_samples: 50               # samples before the first estimate
    loss: huber                   # huber | soft_l1 | cauchy (robust) | linear (eq. 18)
    max_condition_number: 100.0   # estimates above it (one direction barely excited) not published
    fit_bias: true                # fit a constant force offset (F/T bias, unknown equilibrium)
    # equilibrium: [0.0241, 0.3564]  # known equilibrium (x, y) [m]; leave unset when unknown
    reaction_wrench: false        # true when the sensor reports the end effector's reaction
    queue_depth: 1000             # wrench and pose subscription depth
    publish_rate: 5.0             # estimate rate [Hz]
    marker_scale: 0.0005          # ellipse size [m per N/m]
    marker_thickness: 0.002       # ellipse marker height [m]
