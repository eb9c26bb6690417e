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
    # range errors are not white here: per tag-anchor pair a constant plus a function of
    # where the tag is, repeated on the outbound and the return pass (docs/tiers-uwb-case2.md,
    # "Diagnosis"); taken as white noise at 38 Hz per pair they made the filter stiff
    # (overconfident: 72-302 ranges gated as NLOS, 0-4 with the model below; the anchors
    # pulled 2-19 survey sigmas).  The per-pair correlated error model, with its a-priori
    # parameters (the spread of the pair offsets measured on TIERS case 4, 1 m, 10 s; not
    # fitted here):
    pair_error_sigma_m: 0.086
    pair_error_length_m: 1.0
    pair_error_tau_s: 10.0
    # the carrier is pushed along its track and stops only at the ends: the driving model
    # throughout (the adaptive switch parked it while it drove at 0.19 m/s and restarted
    # it about 2 s after each turn; a parked node is only noisier in the driving model)
    motion: moving
