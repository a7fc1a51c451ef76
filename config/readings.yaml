# The channel readings run through the protocol by `comm-planner compare-readings`.
# Pre-registered in docs/results/readings_preregistration.md before the first run: the factors,
# the levels, why the others are fixed, the checks and the criterion. Each reading lists only
# the settings where it departs from the legacy reading (core/readings.py LEGACY_READING:
# sigma_next 1, next_move gaussian, next_md_weight belief, virtual_mix headway, missing_leader
# cap, thwf_feature normalised, feature_scales dataset).
format: comm_planner.readings/1
readings:
  # the full 2 x 3 factorial of the two factors that move the channel figures (screen)
  legacy: {}
  raw: {thwf_feature: raw}
  s10: {sigma_next: 10.0}
  s10_raw: {sigma_next: 10.0, thwf_feature: raw}
  s30: {sigma_next: 30.0}
  s30_raw: {sigma_next: 30.0, thwf_feature: raw}
  # one level of each other named option, on the s10_raw point
  s10_raw_scene: {sigma_next: 10.0, thwf_feature: raw, feature_scales: scene}
  s10_raw_linear: {sigma_next: 10.0, thwf_feature: raw, next_move: linear}
  s10_raw_own: {sigma_next: 10.0, thwf_feature: raw, next_md_weight: own}
  s10_raw_risk: {sigma_next: 10.0, thwf_feature: raw, virtual_mix: risk}
  s10_raw_noleader: {sigma_next: 10.0, thwf_feature: raw, missing_leader: none}
