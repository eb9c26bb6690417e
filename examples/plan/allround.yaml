# The simulator's `allround` scene as a planning scenario: one UGV that only turns,
# three MAVs in front of it, four low box stacks ahead, left, right and behind-left,
# and the blind spots behind them, spread over far more bearing than the lidar's FoV.
# The UGV turns with its MAVs; they sweep the bearings together inside its FoV.
fov_h_rad: 1.5708
fov_v_rad: 0.438
ugvs:
  - {id: ugv0, x: 0.0, y: 0.0, yaw: 0.0, lidar_height_m: 0.4, max_yaw_rate_rad_s: 0.6}
mavs:
  - {id: mav0, x: 3.5, y: 1.4, altitude_m: 0.7}
  - {id: mav1, x: 3.5, y: -1.4, altitude_m: 0.7}
  - {id: mav2, x: 4.3, y: 0.0, altitude_m: 0.7}
limits: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, turning_radius_m: 0.5,
         min_altitude_m: 0.5, max_altitude_m: 4.0}
obstacles:
  - {min: [4.9, -0.8, 0.0], max: [6.1, 0.8, 0.85]}
  - {min: [-0.3, 4.5, 0.0], max: [1.3, 5.5, 0.85]}
  - {min: [-0.3, -5.5, 0.0], max: [1.3, -4.5, 0.85]}
  - {min: [-4.6, 2.4, 0.0], max: [-3.4, 3.6, 0.85]}
neighborhoods:                # blind spots behind the boxes
  - {x: 7.2, y: 0.6, radius: 0.5}
  - {x: 7.2, y: -0.6, radius: 0.5}
  - {x: 0.0, y: 6.8, radius: 0.5}
  - {x: 1.2, y: 6.8, radius: 0.5}
  - {x: 0.0, y: -6.8, radius: 0.5}
  - {x: 1.2, y: -6.8, radius: 0.5}
  - {x: -5.4, y: 3.6, radius: 0.5}
  - {x: -4.6, y: 4.6, radius: 0.5}
