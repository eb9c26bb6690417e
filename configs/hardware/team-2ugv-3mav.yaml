# A two-UGV / three-MAV team on the paper's hardware (docs/hardware.md).
# UGVs: Livox Horizon (livox_ros2_driver, PointCloud2) + wheel/VIO odometry + DWM1001 on a mast.
# MAVs: PX4 v1.16 over uXRCE-DDS (namespaces /px4_N/fmu), RealSense D435 depth, VIO odometry,
#       downward range finder, DWM1001 under the frame.
# UWB node ids are the robot ids (the bus convention: ranges on /uwb/tof/n_ugv1/n_mav2/distance);
# give robots.<id>.uwb.node to use another id (e.g. the TIERS-style numbers).
# Team frame: ENU-like, x/y horizontal, z up; its heading is fixed by the UWB origin/axis nodes,
# so each MAV's px4.local_frame says where its EKF2 origin is and where north points in it
# (measure at set-up: bring-up checklist step 4).
uwb:
  baud: 115200
  no_frame_timeout_s: 5.0
  # Peer-to-peer firmware (module-to-module ranging between moving robots), one line per pair:
  #   "RANGE 5C19 -> 0CA8 : 2345 mm"   (used with --protocol line)
  line_pattern: 'RANGE (?P<node>[0-9A-Fa-f]{4}) -> (?P<peer>[0-9A-Fa-f]{4}) : (?P<distance>\d+) mm'
  distance_scale_to_m: 0.001
  max_range_m: 60.0

px4:                       # defaults; each MAV's robots.<id>.px4 block is what its driver uses
  release: "1.16"
  setpoint_rate_hz: 10.0
  pre_offboard_s: 1.0
  limits: {max_speed_xy_mps: 1.5, max_speed_z_mps: 0.7, max_yawspeed_radps: 0.6}
  geofence: {min: [-20.0, -20.0, 0.0], max: [20.0, 20.0, 8.0]}

robots:
  ugv1:
    role: ugv
    uwb: {address: "5C19", T_base_antenna: {xyz_m: [0.0, 0.0, 0.62]}}
    lidar:
      topic: /ugv1/livox/lidar
      type: sensor_msgs/msg/PointCloud2       # livox_ros2_driver xfer_format 0
      T_base_sensor: {xyz_m: [0.18, 0.0, 0.41], rpy_rad: [0.0, 0.0, 0.0]}
    odometry: {topic: /ugv1/odom, type: nav_msgs/msg/Odometry}
  ugv2:
    role: ugv
    uwb: {address: "0CA8", T_base_antenna: {xyz_m: [0.0, 0.0, 0.62]}}
    lidar:
      topic: /ugv2/livox/lidar
      type: livox_interfaces/msg/CustomMsg    # livox_ros2_driver xfer_format 1
      T_base_sensor: {xyz_m: [0.18, 0.0, 0.41]}
    odometry: {topic: /ugv2/odom, type: nav_msgs/msg/Odometry}
  mav1:
    role: mav
    uwb: {address: "111C", T_base_antenna: {xyz_m: [0.0, 0.0, -0.06]}}
    camera:
      image_topic: /mav1/camera/depth/image_rect_raw
      info_topic: /mav1/camera/depth/camera_info
      depth_scale_m: 0.001
      T_base_sensor: {xyz_m: [0.09, 0.0, -0.02], rpy_rad: [0.0, 0.2618, 0.0]}   # 15 deg down
    odometry: {topic: /mav1/vio/odom, type: nav_msgs/msg/Odometry}
    rangefinder: {topic: /mav1/rangefinder/range, T_base_sensor: {xyz_m: [0.0, 0.0, -0.05], rpy_rad: [0.0, 1.5708, 0.0]}}
    px4:
      namespace: /px4_1/fmu
      system_id: 2
      limits: {max_speed_xy_mps: 1.5, max_speed_z_mps: 0.7, max_yawspeed_radps: 0.6}
      geofence: {min: [-20.0, -20.0, 0.0], max: [20.0, 20.0, 8.0]}
      local_frame: {origin_m: [2.0, 0.0, 0.0], north_yaw_rad: 1.5708}
  mav2:
    role: mav
    uwb: {address: "1150", T_base_antenna: {xyz_m: [0.0, 0.0, -0.06]}}
    camera:
      image_topic: /mav2/camera/depth/image_rect_raw
      info_topic: /mav2/camera/depth/camera_info
      T_base_sensor: {xyz_m: [0.09, 0.0, -0.02], rpy_rad: [0.0, 0.2618, 0.0]}
    odometry: {topic: /mav2/vio/odom, type: nav_msgs/msg/Odometry}
    rangefinder: {topic: /mav2/rangefinder/range, T_base_sensor: {xyz_m: [0.0, 0.0, -0.05], rpy_rad: [0.0, 1.5708, 0.0]}}
    px4:
      namespace: /px4_2/fmu
      system_id: 3
      geofence: {min: [-20.0, -20.0, 0.0], max: [20.0, 20.0, 8.0]}
      local_frame: {origin_m: [4.0, 0.0, 0.0], north_yaw_rad: 1.5708}
  mav3:
    role: mav
    uwb: {address: "4B2D", T_base_antenna: {xyz_m: [0.0, 0.0, -0.06]}}
    camera:
      image_topic: /mav3/camera/depth/image_rect_raw
      info_topic: /mav3/camera/depth/camera_info
      T_base_sensor: {xyz_m: [0.09, 0.0, -0.02], rpy_rad: [0.0, 0.2618, 0.0]}
    odometry: {topic: /mav3/vio/odom, type: nav_msgs/msg/Odometry}
    rangefinder: {topic: /mav3/rangefinder/range, T_base_sensor: {xyz_m: [0.0, 0.0, -0.05], rpy_rad: [0.0, 1.5708, 0.0]}}
    px4:
      namespace: /px4_3/fmu
      system_id: 4
      geofence: {min: [-20.0, -20.0, 0.0], max: [20.0, 20.0, 8.0]}
      local_frame: {origin_m: [6.0, 0.0, 0.0], north_yaw_rad: 1.5708}
