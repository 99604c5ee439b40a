# stiffness_shaper: Cartesian stiffness shaping for a planar arm of VSA joints.
# ros2 run vsa_ros stiffness_shaper --ros-args --params-file config/stiffness_shaper.param.yaml
/**:  # every node started with this file, whatever its name or namespace
  ros__parameters:
    link_lengths: [0.1, 0.1, 0.1, 0.1]         # base to end effector [m]
    joint_names: [qbmove1, qbmove2, qbmove3, qbmove4]
    joint_position_limits: [-3.141592653589793, 3.141592653589793]  # [rad], all joints
    joint_stiffness_limits: [0.5, 13.0]        # [N*m/rad], all joints
    initial_stiffness: 5.0                     # first solve's start [N*m/rad]
    initial_positions: [0.5, 0.5, 0.5, 0.5]    # first solve's start when a request has none [rad]
    n_starts: 10                               # local solves when a request asks for the default
    position_tolerance: 1.0e-6                 # [m]
    objective_tolerance: 1.0e-6                # eq. 13 norm [N/m]
    frame_id: base_link
    marker_scale: 0.0005                       # ellipse size [m per N/m]
    joint_naming: vsa_ros                      # robot_description joints: <name>_shaft; or qbrobotics
    solve_time_budget: 5.0                     # [s] then the best found, status time_budget
