# Parameters of the qbmove_driver lifecycle node (vsa_ros/nodes/qbmove_driver_node.py).
# All are read once at configure and validated together (vsa_ros/io/driver_config.py).
#
# `port` has no default on purpose: the node refuses to configure without it. Give it on the
# command line, e.g.
#   ros2 run vsa_ros qbmove_driver --ros-args \
#     --params-file config/qbmove_driver.param.yaml -p port:=/dev/ttyUSB0
# (a stable udev name such as /dev/serial/by-id/usb-FTDI_..., or the pty path vsa_sim prints).
# Lifecycle: configure opens the port, activate powers the motors, deactivate switches them off,
# cleanup closes the port; `autostart: true` does configure + activate at start.
/**:  # every node started with this file, whatever its name or namespace
  ros__parameters:
    baudrate: 2000000          # [baud] v6 boards run at 2 Mbaud (qbmove-protocol.md §3.8)
    device_ids: [1]            # board IDs on this port (1..255, unique), in cycle order
    # joint_names: [arm_joint1] # one per board; default qbmove<ID>. Joints are
    #                           # <name>_motor1, <name>_motor2, <name>_shaft
    joint_naming: vsa_ros      # or qbrobotics: <name>_motor_1_joint, _motor_2_joint, _shaft_joint
    # 100 Hz: one bus cycle is SET_INPUTS + GET_MEASUREMENTS + GET_CURRENTS per board; through
    # an FTDI adapter each request/reply costs ~1 ms (latency timer at 1 ms, §3.10), so 4 boards
    # need ~8 ms per cycle. 100 Hz is what the official joint_state_controller publishes (§3.10)
    # and leaves that margin; raise it for fewer boards or the simulator (bench/driver_rate.py).
    rate: 100.0                # [Hz]
    timeout: 0.01              # [s] per request attempt (§10: 5-20 ms for v6 boards)
    retries: 2                 # extra attempts after a failed request (3 attempts in all)
    motor_limits: [-2.876, 2.876]  # [rad] commands are clamped to these (firmware default §3.2)
    read_currents: true        # motor currents as effort [A]
    combined_read: false       # true: one CMD 134 per board; wrong on NMMI v6 firmware (§8.1)
    power_on_activate: true    # lifecycle activate powers the motors (else only ~/activate)
    watchdog: 0.5              # [s] firmware switches the motors off without traffic; 0 = off
    use_ack: false             # CMD_SET_INPUTS_ACK, firmware >= 6.2 only
    reconnect_period: 0.5      # [s] between reopen attempts / probes of a silent board
    diagnostics_period: 1.0    # [s]
    # cpu_affinity: [1]        # pin the bus thread to these CPUs; default not pinned
    autostart: false
