# Defaults of attitude_node; use with: --ros-args --params-file attitude_node.yaml
# ('/**' matches the node under any name or namespace.) Generated from
# quat_tools/parameters.py: python -m quat_tools.parameters > this file
/**:
  ros__parameters:
    orientation_type: QuaternionStamped # or PoseStamped, Odometry, TFMessage, ... (read-only)
    base_frame: world              # frame_id of the outputs, the base frame {A}
    body_frame: base_link          # the body frame {B}
    increment_frame: body          # body: q <- q * dq (right-multiply); base: q <- dq * q
    initial_attitude: [1.0, 0.0, 0.0, 0.0] # [w, x, y, z], at start and after ~/reset
    norm_tolerance: 0.01           # reject input quaternions with | |q| - 1 | above this
    matrix_tolerance: 1.0e-05      # reject matrices with max |R^T R - I| above this
    matrix_order: row_major        # or column_major (many camera drivers)
    imu_mode: angular_velocity     # or orientation (Imu.orientation), fused (gyro + accelerometer)
    use_magnetometer: false
    magnetic_declination: 0.0      # rad, east positive
    fusion_tau_acc: 3.0            # s, inclination correction time constant
    fusion_tau_mag: 9.0            # s, heading correction time constant
    fusion_bias_clip: 0.015        # rad/s, largest gyro bias
    fusion_rest_time: 0.3          # s still before rest
    fusion_rest_gyro: 0.0349       # rad/s, rest detection
    fusion_rest_acc: 0.5           # m/s^2, rest detection
    fusion_acc_disturbance: 1.0    # m/s^2, counted disturbed
    fusion_max_acc: 160.0          # m/s^2, larger is rejected
    fusion_mag_rejection: true
    fusion_mag_offset_tracking: true # a magnet on the robot: learnt while it turns
    imu_max_dt: 1.0                # s; a longer gyro gap is rejected and restarts dt
    time_jump_threshold: 1.0       # s; a larger jump back in a topic's stamps resets
    rpy_restart_angle: 1.5707963267948966 # rad (90 deg); a larger step of the attitude restarts the RPY branch
    vector_timing: stamp           # or latest (the latest attitude, no waiting)
    attitude_history: 10.0         # s, for vector_timing stamp
    vector_timeout: 0.1            # s a vector waits for a later attitude
    input_convention: enu_flu      # or ned_frd (PX4, most AHRS)
    output_convention: enu_flu     # or ned_frd (PX4, MAVROS); /tf stays REP 103
    mounting_rotation: [1.0, 0.0, 0.0, 0.0] # [w, x, y, z] of the sensor in the body
    mounting_from_tf: false        # mountings from /tf_static (read-only)
    gyro_bias: [0.0, 0.0, 0.0]     # rad/s, subtracted from every gyro rate
    magnetometer_offset: [0.0, 0.0, 0.0] # tesla, hard iron (calibrate-magnetometer)
    magnetometer_matrix: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] # 3x3 row-major, soft iron
    accel_offset: [0.0, 0.0, 0.0]  # m/s^2 (calibrate-accelerometer)
    accel_matrix: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0] # 3x3 row-major
    bias_capture_duration: 2.0     # s of samples ~/capture_gyro_bias averages
    bias_capture_max_std: 0.02     # rad/s; a capture that moved more fails
    tare_mode: yaw                 # or full
    tare_window: 0.0               # s averaged by ~/tare; 0: one sample
    publish_rpy: true
    publish_matrix: true
    publish_tf: false
    reverse_tf: false
    tf_max_rate: 0.0               # Hz; 0: every attitude output
    publish_angular_velocity: false
    publish_imu: false
    imu_remove_gravity: false
    publish_acceleration_world: false
    gravity: 9.80665               # m/s^2, standard gravity
    orientation_stddev: 0.01       # rad, of absolute inputs without a covariance
    propagate_covariance: true
    gyro_noise_density: 0.0002     # rad/s/sqrt(Hz), gyro white noise
    gyro_bias_stddev: 0.005        # rad/s, unknown gyro bias
    gyro_bias_random_walk: 0.0     # rad/s^2/sqrt(Hz), bias random walk
    qos_reliability: reliable      # or best_effort (read-only)
    qos_history: keep_all          # or keep_last (read-only)
    qos_depth: 1000                # (read-only)
    lifecycle: false               # managed node (read-only)
