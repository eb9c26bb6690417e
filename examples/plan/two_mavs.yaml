# One fixed UGV that only turns, two MAVs, eleven blind spots around three boxes.
# The neighbourhood right behind the first box cannot be seen by the lidar at any
# altitude inside its vertical FoV: the planner reports it as skipped.
fov_h_rad: 1.5708            # horizontal FoV of the UGV lidar (pi/2, as in the paper)
fov_v_rad: 0.438             # vertical FoV (Livox Horizon: 25.1 deg)
ugvs:
  - {id: ugv1, x: 0.0, y: 0.0, yaw: 0.0, lidar_height_m: 0.4, max_yaw_rate_rad_s: 0.6}
mavs:
  - {id: mav1, x: 2.5, y: 0.65, altitude_m: 0.8}
  - {id: mav2, x: 2.5, y: -0.65, altitude_m: 0.8}
limits: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, turning_radius_m: 0.5,
         min_altitude_m: 0.5, max_altitude_m: 4.0}
obstacles:                    # axis-aligned boxes
  - {min: [3.0, -1.0, 0.0], max: [4.0, 1.0, 1.2]}
  - {min: [6.0, 2.0, 0.0], max: [6.8, 3.0, 0.5]}
  - {min: [5.5, -3.8, 0.0], max: [6.5, -3.0, 2.5]}
neighborhoods:                # regions to survey
  - {x: 6.0, y: 0.5, radius: 0.6}
  - {x: 5.0, y: 3.0, radius: 0.5}
  - {x: 7.5, y: -5.8, radius: 0.5}
  - {x: 4.0, y: -4.0, radius: 0.5}
  - {x: 8.0, y: 4.0, radius: 0.7}
  - {x: 3.0, y: 5.0, radius: 0.5}
  - {x: 6.0, y: -5.0, radius: 0.5}
  - {x: 9.5, y: 3.6, radius: 0.6}
  - {x: 5.0, y: -2.2, radius: 0.4}
  - {x: 2.0, y: -5.5, radius: 0.5}
  - {x: 7.0, y: 6.5, radius: 0.5}
