"""
`vsa_demo`: the whole method on the simulator, in one command, with figures and a summary table.

What it runs, every node a separate process talking over real DDS (method.md, "The pipeline"):

1. ``vsa_sim``: four simulated qbmove boards (qbmove Advanced firmware, FW-ADV, the simulator's
   default, with its sign quirk: the arm's joint angles are the host's, qbmove-protocol.md §3.5),
   each with its own asymmetric springs, on pseudo-terminals, coupled through a planar 4-link arm
   of 0.1 m links, with the perturbing robot and its F/T sensor.
2. ``qbmove_driver`` on the boards' pty (a lifecycle node: configured and activated through its
   ``~/change_state`` service, as a launch file would).
3. ``lwpr_controller`` with one LWPR inverse model per joint; when the model directory holds no
   model yet, it is trained first from the five training patterns (article Fig. 3) with a progress
   bar.
4. ``stiffness_shaper`` and ``stiffness_estimator``.

Then, for the article's diagonal-only objective (eq. 13) and for the full-matrix option (k12
shaped too, towards 0): ask the shaper for the target, apply it, wait for the arm to settle, read
the simulator's true K_c, perturb the end effector, and read the estimator's K_c. The table
compares commanded, true and estimated K_c, the ellipse orientation error (degrees and the
article's percentage, angle / 180 deg) and the solve time. The figures go to the output folder
(PNG): actuator tracking (article Fig. 5), relearning after a spring change (Fig. 6), measured and
re-estimated forces (Fig. 10) and the arm with its stiffness ellipses (Fig. 11); `summary.json`
holds the table's numbers and the figure paths.

Every child runs in its own process group with the Fast DDS profile of config/ (fast discovery),
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a DDS domain of its own and ROS_LOG_DIR in the output
folder; its output goes to ``<output>/logs/<name>.log``. At the end (also after an error or
Ctrl-C) the children get SIGINT, then SIGKILL if they linger; the demo checks that none is left and
removes the Fast DDS shared-memory segments its children left behind (only segments no live
process uses). Exit status: 0 when the pipeline ran and the acceptance figures hold, 1 when a
figure misses its bound, 2 when a step failed (the message names the step and what is missing).

The package: `cli` (the command line, `main`), `settings` (constants, durations, errors, the
config and executable look-up, parameter files), `processes` (child supervision, the children's
environment, shared-memory cleanup), `client` (the demo's rclpy node), `pipeline` (the run over
ROS), `report` (cases, table, acceptance checks, the pipeline's figures), `actuator_experiment`
(Fig. 5 and 6 on one board, without ROS) and `figures` (the plots).

"""
