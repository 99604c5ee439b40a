# Parameters of the lwpr_controller node (vsa_ros/nodes/lwpr_controller_node.py).
# All are read once at start (read-only). Units SI: rad, rad/s, s, N*m/rad, N*m/A.
#
# joint_names and torque_constant have no default on purpose: the node refuses to start without
# them. The values below match vsa_sim's simulated boards (qbmove_physics.py: 1.5 A per N*m of
# spring torque, so 1 / 1.5 N*m/A); measure torque_constant on real boards (motor torque constant
# times gear ratio, or one calibration against a known load).
#   ros2 run vsa_ros lwpr_controller --ros-args --params-file config/lwpr_controller.param.yaml
/**:  # every node started with this file, whatever its name or namespace
  ros__parameters:
    joint_names: [qbmove1]       # as the driver names the boards (<name>_motor1, _motor2, _shaft)
    torque_constant: 0.6667      # [N*m/A] spring-side torque constant of motor 1 (observer scale)
    torque_constant_ratio: 1.0   # motor 2 / motor 1
    estimate_torque_ratio: false # identify the ratio from the unloaded torque balance
    observer_bin_memory: 40      # samples per observer deflection bin: two rests at 100 Hz
    # Directory of <joint>.lwpr files (created on the first save) or, for one joint, the file.
    # Each model has its observer's tables beside it (<file>.observer.npz). Empty: no files.
    model_path: ''
    save_period: 60.0            # [s] periodic atomic save when something was learned; 0 = off
    learning: true               # online learning at start (~/set_learning switches it)
    require_identified: true     # learn only after the observer identified both springs
    follow_observer: true        # identified springs become the prior (false: prior_k, prior_a)
    equilibrium_from_torque: true  # rests learned at x - T / S, T the currents' spring torque
                                   # (shaft friction and loads removed; false: where it stopped)
    # Quasi-static gate: speeds over >= velocity_window below the thresholds for min_duration.
    # One 12-bit encoder quantum (1.5 mrad) over 0.1 s is 0.015 rad/s, well below 0.05.
    max_shaft_speed: 0.05        # [rad/s]
    max_motor_speed: 0.05        # [rad/s]
    min_duration: 0.1            # [s]
    velocity_window: 0.1         # [s]
    # Static prior (method.md eq. 4-5, both springs nominal); the LWPR learns the residual.
    prior_k: 0.0223              # [N*m]
    prior_a: 6.8465              # [1/rad]
    max_preset: 0.65             # [rad] largest (q1 - q2) / 2: 13 N*m/rad with nominal springs
    command_period: 0.1          # [s] re-send motor commands of the current references; 0 = off
    trajectory_period: 0.02      # [s] references sampled from a joint_trajectory
    queue_depth: 100             # joint_states subscription depth
    warning_period: 5.0          # [s] throttle of clamp / refusal warnings
