# TIERS UWB dataset, case 2, inside responders (shared recording: inside_responders/over_parallel_2).
# Four fixed platforms are anchors; the two UWB modules on one carrier are tracked.
# Node -> body mapping derived from the data (docs/tiers-uwb-case2.md, covis.evaluation.derive_node_mapping): nodes 1-4 are the
# platforms (1 = /platform_01, 2 = /platform_02, 3 = /platform_03, 4 = /platform_04), node 5 is
# module uwb_01 and node 6 module uwb_02.
# Survey: each platform's position is the mean of its first 3 s of motion capture
# (the platforms stay put between the recordings of a layout; the published poses are
# constant at cm resolution, hence position_sigma_m 0.005).
# Carrier height: 1.2 m (known setup).  Truth topics are for evaluation only.
ranges:
  topic_pattern: "/uwb/tof/n_{a}/n_{b}/distance"
  offset_m: 0.0
  stamp: bag             # platform header stamps are 0: use the bag receive time
  unmatched_topics: skip
  max_range_m: 30.0
nodes:
  "1": {position: [2.69, 2.40, 0.21], position_sigma_m: 0.005}
  "2": {position: [3.75, 2.39, 0.21], position_sigma_m: 0.005}
  "3": {position: [3.77, 3.29, 0.21], position_sigma_m: 0.005}
  "4": {position: [2.70, 3.29, 0.21], position_sigma_m: 0.005}
  "5": {truth: /vrpn_client_node/uwb_01/pose, role: static, height_m: 1.2}
  "6": {truth: /vrpn_client_node/uwb_02/pose, role: static, height_m: 1.2}
# origin/axis are required by today's loader; with anchors the gauge comes from them
origin: "1"
axis: "2"
epoch_s: 0.1
localizer:
  tracker:
    # antenna delay: the 0.4 m offset of the DWM1001 modules is declared (the per-epoch
    # baseline uses the same); estimating a common offset state instead trades against
    # the along-track position on the small inside layout (docs/tiers-uwb-case2.md)
    bias: none
    bias_prior_m: 0.4
