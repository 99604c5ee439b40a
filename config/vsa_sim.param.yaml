# vsa_sim: simulated qbmove boards on ptys, the 4 x 0.1 m VSA arm they form, and the perturbing
# robot with its F/T sensor (method.md eq. 16-21).
# ros2 run vsa_ros vsa_sim --ros-args --params-file config/vsa_sim.param.yaml
# All parameters are read-only (set at start). Unset arrays take the defaults named below.
/**:  # every node started with this file, whatever its name or namespace
  ros__parameters:
    n_boards: 4                   # boards = arm joints, base first
    board_ids: [1, 2, 3, 4]       # device IDs, 1..255, distinct
    asymmetry: [0.0, 0.0, 0.0, 0.0]  # per board: spring k (1 + a) and k (1 - a)
    seed: 0                       # noise, bias and perturbation seed
    flavor: ADV                   # board firmware: ADV (qbmove Advanced) or MMP (Maker Pro)
    link_dir: ''                  # pty symlinks <link_dir>/qbmove<N>; '' = private temp dir
    one_bus: false                # true: all boards on one pty (RS-485 chain)
    bus_collisions: true          # replies of several boards to one request garble, as on RS-485
    diagnostics_period: 1.0       # /diagnostics: does simulated time keep up with wall time [s]
    ports_file: ''                # JSON file listing the ptys; '' = none (stdout only)
    link_length: 0.1              # [m]
    link_inertia: 0.01            # lumped on each shaft [kg*m^2]
    initial_positions: [0.3224, 0.0336, 0.3768, 1.3664]  # [rad], the article's T2-4 start
    initial_stiffness: [5.0, 5.0, 5.0, 5.0]              # [N*m/rad], the article's 5
    frame_id: base_link
    publish_rate: 200.0           # wrench and pose while perturbing [Hz]
    true_stiffness_rate: 10.0     # [Hz]
    true_joint_state_rate: 10.0   # [Hz] true joint angles and stiffnesses (scoring tracking)
    perturb_on_start: false       # or call ~/perturb (std_srvs/SetBool)
    perturbation_amplitude: 0.01  # each way in X and Y [m]; at most 0.015 (the article)
    move_duration: 0.6            # one minimum-jerk move between random waypoints [s]
    dwell_duration: 0.2           # hold at each waypoint [s]
    contact_stiffness: 10000.0    # perturber contact [N/m]
    contact_damping: 10.0         # [N*s/m]
    force_noise_std: 0.05         # F/T noise per axis, Axia80-like [N]
    torque_noise_std: 0.002       # [N*m]
    # force_bias: [0.3, -0.2, 0.1]  # F/T bias [N]; unset: drawn with bias_std
    bias_std: 0.3                 # [N]
