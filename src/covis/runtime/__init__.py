"""covis.runtime: one process per robot over DDS, speaking ROS 2's wire conventions.

- :mod:`covis.runtime.msgs`: ROS 2 Humble message types as Cyclone DDS IDL structs
  (``sensor_msgs::msg::dds_::Range_``...), byte-identical to rosbags' CDR.
- :mod:`covis.runtime.qos`: the QoS profiles ROS 2 nodes match.
- :mod:`covis.runtime.bus`: a participant on ``ROS_DOMAIN_ID`` with ``rt/`` topics,
  default / loopback-only / unicast networks.

Everything here needs the ``dds`` extra (``cyclonedds``); nothing is imported by
``import covis``.
"""
