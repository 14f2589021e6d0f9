# Neobotix MPO-700: four steerable, off-centred (caster) wheels. The values are the paper's Table I.
# Every key: docs/files.md, "Robot file". Lengths in metres, times in seconds, angles in radians.
name: mpo700

# Steering joints S_i in the base frame, x forward, y left, in the paper's order:
# S1 front-right (the coordinating wheel), S2 front-left, S3 rear-left, S4 rear-right.
wheels:
  - {x: 0.24, y: -0.19}
  - {x: 0.24, y: 0.19}
  - {x: -0.24, y: 0.19}
  - {x: -0.24, y: -0.19}

caster_offset: 0.045         # d: distance from the steering axis to the wheel's contact point
wheel_radius: 0.09           # r: converts a wheel's driving velocity into its spin rate

# Bounds the NMPC enforces on every wheel. A number v means [-v, v]; a pair means [min, max].
limits:
  drive_velocity: 0.9        # v_iW [m/s]
  drive_acceleration: 0.5    # a [m/s^2]
  steer_velocity: 2.0        # ω_i [rad/s]

control:
  rate_hz: 75                # control steps per second
  a_init: 0.1                # [m/s^2] open-loop acceleration of Starting
  k_stop: 1.0                # [1/s] open-loop deceleration gain of Stopping (its least value: docs/method.md)
  kp: [4.0, 4.0, 2.0]        # K_P on (x, y, θ) of the state trajectory generation
  kd: [2.0, 2.0, 1.0]        # K_D on (x, y, θ)
  # Optional FSM settings, shown with their defaults:
  # start_speed: 0.03        # [m/s] Starting -> Moving once every joint speed |ṗ_iS| reaches this
  # stop_speed: 0.003        # [m/s] Stopping -> Ready once every joint speed is below this
  # stop_distance: 0.01      # [m] Moving -> Stopping within this distance of the final pose ...
  # stop_angle: 0.02         # [rad] ... and this heading error ...
  # stop_lead: 4.0           # [s] ... and no earlier than this before the reference ends
  # stop_margin: 0.0005      # [m] ... once the predicted landing error has risen this far above its least
  # overrun: 5.0             # [s] Stopping is forced this long after the reference ends
  # noicr_gain: 3.0          # [1/s] gain steering the wheels to a configuration with an ICR
  # noicr_tolerance: 0.001   # [rad] NoICR -> Ready when every wheel is this close to its target
  # icr_tolerance: 0.015     # [rad] an ICR exists when every wheel is this close to the angle it gives
  # dls_damping: 0.01        # damping of the singularity-robust inverse of H(χ)

nmpc:
  horizon: 5                 # N, steps of the prediction horizon
  dt: 0.1                    # δ [s], length of one step
  w_state: 1.0               # scalar or list of n+5 weights on (x, y, θ, β1..βn, v1S, ω): W_χ = I_9
  w_input: 1.0               # scalar or list of 3 weights on (a, a_ω, ω1): W_u = I_3
  # Optional, shown with their defaults:
  # slack_penalty: 1000.0    # weight of the slack variables that soften the bounds
  # bound_margin: 0.02       # fraction of each bound kept free as a safety margin
  # sign_epsilon: 0.01       # [m/s] ε of the sign constraints (8)

# The real robot, driven over ROS 2 (`swmrctl track --target mpo700`): Neobotix's neo_omnidrive_socketcan
# driver with the joints of neo_mpo_700-2. Check them on your robot (its launch and config files,
# `swmrctl track --target mpo700 --dry-run`) before driving it.
hardware:
  interface: neobotix        # Neobotix's driver (the default); ros2_control: see hw/robots/swerve3.yaml
  namespace: ""              # ROS namespace of the robot's nodes ('' for none; --namespace overrides)
  wheels:                    # in the paper's order, as `wheels` above
    - drive: {joint: mpo_700_wheel_front_right_joint}    # paper wheel 1: front-right
      steer: {joint: mpo_700_caster_front_right_joint}
    - drive: {joint: mpo_700_wheel_front_left_joint}     # paper wheel 2: front-left
      steer: {joint: mpo_700_caster_front_left_joint}
    - drive: {joint: mpo_700_wheel_back_left_joint}      # paper wheel 3: rear-left
      steer: {joint: mpo_700_caster_back_left_joint}
    - drive: {joint: mpo_700_wheel_back_right_joint}     # paper wheel 4: rear-right
      steer: {joint: mpo_700_caster_back_right_joint}
  # Optional, shown with their defaults:
  # Each joint may set `sign` (1 or -1) and a steer joint an `offset` [rad]:
  #   steer position = sign · β_i + offset, drive velocity [rad/s] = sign · v_iW / wheel_radius.
  # topics:                  # relative to the namespace unless they start with /
  #   joint_trajectory: drives/joint_trajectory
  #   joint_states: drives/joint_states
  #   emergency_stop_state: emergency_stop_state
  # odometry:                # published while swmrctl drives, as neo_omnidrive_node did (docs/files.md)
  #   publish: true          # nav_msgs/Odometry on `topic`
  #   topic: odom
  #   broadcast_tf: true     # odom_frame -> base_frame on tf_topic (tf2_msgs/TFMessage)
  #   tf_topic: /tf          # absolute, as tf2_ros; `tf` puts it in the namespace
  #   odom_frame: odom
  #   base_frame: base_link
  #   pose_covariance_diagonal: [0.001, 0.001, 1.0e6, 1.0e6, 1.0e6, 0.001]
  #   twist_covariance_diagonal: [0.0001, 0.0001, 1.0e6, 1.0e6, 1.0e6, 0.0001]
  # joint_state_timeout: 0.1 # [s] no joint state for this long stops the robot
  # startup_timeout: 5.0     # [s] wait this long for the driver's topics before giving up
  # emergency_stop_timeout: 0.5      # [s] no e-stop state for this long is an e-stop
  # clock_tolerance: 0.05            # [s] joint-state stamps may be this far off this computer's clock
  # rejected_stamp_limit: 10         # more rejected stamps than this within stamp_window stops the robot
  # stamp_window: 1.0                # [s]
  # frozen_joint_state_timeout: 0.3  # [s] unchanging joint states while moving stop the robot
  # control_overrun: 0.1             # [s] a control step this late after its period stops the robot
