pair_id: S023
kind: discretionary
source:
  format: pair-extract
  files:
  - pairs.csv
  - tracks.csv.gz
  site: us-101
  layout: us-101
  period: 0820am-0835am
  ego_id: 1377
  object_id: 1380
  lead_target_id: -1
  lead_origin_id: -1
  origin_lane: 4
  target_lane: 3
  direction: left
  cross_frame: 6830
  frames:
  - 6730
  - 6880
  ambiguous: false
  notes: ''
window:
  start_frame: 6730
  end_frame: 6880
  cross_frame: 6830
  cross_index: 100
  pre_s: 10.0
  post_s: 5.0
  n_frames: 151
  start_stamp_ns: 1118849430000000000
  end_stamp_ns: 1118849445000000000
road:
  origin_center_y_m: 12.58
  target_center_y_m: 9.16
  lane_width_m: 3.5
  origin_lane_end_x_m: .inf
  target_lane_end_x_m: .inf
  lane_end_source: through lanes
scenes:
- index: 0
  start_frame: 6730
  start_stamp_ns: 1118849430000000000
  split: train
- index: 1
  start_frame: 6732
  start_stamp_ns: 1118849430200000000
  split: train
- index: 2
  start_frame: 6735
  start_stamp_ns: 1118849430500000000
  split: train
- index: 3
  start_frame: 6737
  start_stamp_ns: 1118849430700000000
  split: test
- index: 4
  start_frame: 6740
  start_stamp_ns: 1118849431000000000
  split: train
- index: 5
  start_frame: 6742
  start_stamp_ns: 1118849431200000000
  split: train
- index: 6
  start_frame: 6745
  start_stamp_ns: 1118849431500000000
  split: train
- index: 7
  start_frame: 6747
  start_stamp_ns: 1118849431700000000
  split: test
- index: 8
  start_frame: 6750
  start_stamp_ns: 1118849432000000000
  split: train
- index: 9
  start_frame: 6752
  start_stamp_ns: 1118849432200000000
  split: train
- index: 10
  start_frame: 6754
  start_stamp_ns: 1118849432400000000
  split: train
- index: 11
  start_frame: 6757
  start_stamp_ns: 1118849432700000000
  split: test
- index: 12
  start_frame: 6759
  start_stamp_ns: 1118849432900000000
  split: test
- index: 13
  start_frame: 6762
  start_stamp_ns: 1118849433200000000
  split: train
- index: 14
  start_frame: 6764
  start_stamp_ns: 1118849433400000000
  split: train
- index: 15
  start_frame: 6767
  start_stamp_ns: 1118849433700000000
  split: train
- index: 16
  start_frame: 6769
  start_stamp_ns: 1118849433900000000
  split: train
- index: 17
  start_frame: 6772
  start_stamp_ns: 1118849434200000000
  split: train
- index: 18
  start_frame: 6774
  start_stamp_ns: 1118849434400000000
  split: test
- index: 19
  start_frame: 6777
  start_stamp_ns: 1118849434700000000
  split: test
- index: 20
  start_frame: 6779
  start_stamp_ns: 1118849434900000000
  split: train
- index: 21
  start_frame: 6781
  start_stamp_ns: 1118849435100000000
  split: train
- index: 22
  start_frame: 6784
  start_stamp_ns: 1118849435400000000
  split: test
- index: 23
  start_frame: 6786
  start_stamp_ns: 1118849435600000000
  split: train
- index: 24
  start_frame: 6789
  start_stamp_ns: 1118849435900000000
  split: test
- index: 25
  start_frame: 6791
  start_stamp_ns: 1118849436100000000
  split: train
- index: 26
  start_frame: 6794
  start_stamp_ns: 1118849436400000000
  split: test
- index: 27
  start_frame: 6796
  start_stamp_ns: 1118849436600000000
  split: train
- index: 28
  start_frame: 6799
  start_stamp_ns: 1118849436900000000
  split: train
- index: 29
  start_frame: 6801
  start_stamp_ns: 1118849437100000000
  split: train
- index: 30
  start_frame: 6803
  start_stamp_ns: 1118849437300000000
  split: train
- index: 31
  start_frame: 6806
  start_stamp_ns: 1118849437600000000
  split: train
- index: 32
  start_frame: 6808
  start_stamp_ns: 1118849437800000000
  split: train
- index: 33
  start_frame: 6811
  start_stamp_ns: 1118849438100000000
  split: test
- index: 34
  start_frame: 6813
  start_stamp_ns: 1118849438300000000
  split: train
- index: 35
  start_frame: 6816
  start_stamp_ns: 1118849438600000000
  split: train
- index: 36
  start_frame: 6818
  start_stamp_ns: 1118849438800000000
  split: train
- index: 37
  start_frame: 6821
  start_stamp_ns: 1118849439100000000
  split: train
- index: 38
  start_frame: 6823
  start_stamp_ns: 1118849439300000000
  split: test
- index: 39
  start_frame: 6826
  start_stamp_ns: 1118849439600000000
  split: train
- index: 40
  start_frame: 6828
  start_stamp_ns: 1118849439800000000
  split: train
- index: 41
  start_frame: 6830
  start_stamp_ns: 1118849440000000000
  split: train
- index: 42
  start_frame: 6833
  start_stamp_ns: 1118849440300000000
  split: test
- index: 43
  start_frame: 6835
  start_stamp_ns: 1118849440500000000
  split: test
- index: 44
  start_frame: 6838
  start_stamp_ns: 1118849440800000000
  split: test
- index: 45
  start_frame: 6840
  start_stamp_ns: 1118849441000000000
  split: train
- index: 46
  start_frame: 6843
  start_stamp_ns: 1118849441300000000
  split: train
- index: 47
  start_frame: 6845
  start_stamp_ns: 1118849441500000000
  split: train
- index: 48
  start_frame: 6848
  start_stamp_ns: 1118849441800000000
  split: test
- index: 49
  start_frame: 6850
  start_stamp_ns: 1118849442000000000
  split: train
seed: 0
counts:
  messages: 151
  scenes: 50
  scenes_wanted: 50
  usable_starts: 121
  train: 35
  test: 15
  rows:
    ego: 151
    object: 151
    lead_target: 0
    lead_origin: 0
  others: 0
assumptions:
  size_assumed_vehicle_ids:
  - 1377
  - 1380
  assumed_length_m: 4.8
  assumed_width_m: 1.9
format: comm_planner.pair/1
topic: /scene_state
msgtype: comm_planner_msgs/msg/SceneState
type_hash: RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
digests:
  S023.mcap: b82f80e3ad8748b0bf8ff28b7017637c3afd244d31f569cfb7914f9dcfa0ed52
