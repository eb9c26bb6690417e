# TIERS UWB dataset, case 4 test 1: 8 DWM1001 UWB nodes, 7 TurtleBots under OptiTrack.
# Node -> robot mapping derived from the data (docs/tiers-uwb-case4.md,
# covis.evaluation.derive_node_mapping): node k rides on turtlebot k for
# k = 1..7; node 8 is on no tracked robot (it sits ~0.3 m from node 5).
# Truth topics are read for evaluation only; the estimator never sees them.
ranges:
  topic_pattern: "/uwb/tof/n_{a}/n_{b}/distance"
  offset_m: 0.0          # no external calibration: the bias is self-calibrated (below)
  stamp: bag             # header stamps of this recording are on another clock
  unmatched_topics: skip
  max_range_m: 30.0
nodes:
  "1": {truth: /vrpn_client_node/turtlebot1/pose, role: static}
  "2": {truth: /vrpn_client_node/turtlebot2/pose, role: static}
  "3": {truth: /vrpn_client_node/turtlebot3/pose, role: static}
  "4": {truth: /vrpn_client_node/turtlebot4/pose, role: static}
  "5": {truth: /vrpn_client_node/turtlebot5/pose, role: static}
  "6": {truth: /vrpn_client_node/turtlebot6/pose, role: static}
  "7": {truth: /vrpn_client_node/turtlebot7/pose, role: static}
  "8": {}
origin: "1"
axis: "2"
epoch_s: 0.1
localizer:
  # The range tracker (covis.localization.tracker): every range at its own stamp, per-node
  # parked/driving motion model switched from the data, one common range offset (antenna
  # delay) estimated as a state from the ranges being processed.  One config for the
  # recordings of this team, parked or driving (docs/tiers-uwb-case4.md).
  tracker:
    bias: common
evaluation:
  # evaluation only (docs/tiers-uwb-case4.md, "Antenna lever arm"): also report the error
  # against the UWB antenna position p + R(yaw) l, with one body-frame lever arm l fitted
  # jointly with the alignments (metrics.json antenna_frame_truth).  The headline rmse_m
  # keeps the mocap body origin as truth; the estimator never sees any of it.
  lever_arm: fit
