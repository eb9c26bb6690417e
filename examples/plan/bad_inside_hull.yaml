# Bad input on purpose: neighbourhood 1 covers the UGV (covis plan exits 2).
fov_h_rad: 1.5708
fov_v_rad: 0.438
ugvs: [{id: ugv1, x: 0, y: 0}]
mavs: [{id: mav1, x: 2.5, y: 0.4, altitude_m: 0.8}]
limits: {max_speed_m_s: 1.0, max_accel_m_s2: 0.5, turning_radius_m: 0.5, min_altitude_m: 0.5, max_altitude_m: 4.0}
neighborhoods:
  - {x: 6.0, y: 0.5, radius: 0.6}
  - {x: 0.2, y: 0.1, radius: 0.5}
