pair_id: S008
kind: discretionary
source:
  format: pair-extract
  files:
  - pairs.csv
  - tracks.csv.gz
  site: us-101
  layout: us-101
  period: 0750am-0805am
  ego_id: 1003
  object_id: 1022
  lead_target_id: 1002
  lead_origin_id: -1
  origin_lane: 5
  target_lane: 4
  direction: left
  cross_frame: 2896
  frames:
  - 2796
  - 2929
  ambiguous: true
  notes: object changed lane inside the window at t=-1.4 s (relative to crossing); lead_target changed
    lane at t=-2.6 s
window:
  start_frame: 2796
  end_frame: 2929
  cross_frame: 2896
  cross_index: 100
  pre_s: 10.0
  post_s: 3.3
  n_frames: 134
  start_stamp_ns: 1118847258500000000
  end_stamp_ns: 1118847271800000000
road:
  origin_center_y_m: 16.03
  target_center_y_m: 12.58
  lane_width_m: 3.5
  origin_lane_end_x_m: .inf
  target_lane_end_x_m: .inf
  lane_end_source: through lanes
scenes:
- index: 0
  start_frame: 2796
  start_stamp_ns: 1118847258500000000
  split: train
- index: 1
  start_frame: 2798
  start_stamp_ns: 1118847258700000000
  split: train
- index: 2
  start_frame: 2800
  start_stamp_ns: 1118847258900000000
  split: train
- index: 3
  start_frame: 2802
  start_stamp_ns: 1118847259100000000
  split: train
- index: 4
  start_frame: 2804
  start_stamp_ns: 1118847259300000000
  split: train
- index: 5
  start_frame: 2807
  start_stamp_ns: 1118847259600000000
  split: train
- index: 6
  start_frame: 2809
  start_stamp_ns: 1118847259800000000
  split: train
- index: 7
  start_frame: 2811
  start_stamp_ns: 1118847260000000000
  split: test
- index: 8
  start_frame: 2813
  start_stamp_ns: 1118847260200000000
  split: test
- index: 9
  start_frame: 2815
  start_stamp_ns: 1118847260400000000
  split: test
- index: 10
  start_frame: 2817
  start_stamp_ns: 1118847260600000000
  split: train
- index: 11
  start_frame: 2819
  start_stamp_ns: 1118847260800000000
  split: train
- index: 12
  start_frame: 2821
  start_stamp_ns: 1118847261000000000
  split: train
- index: 13
  start_frame: 2823
  start_stamp_ns: 1118847261200000000
  split: train
- index: 14
  start_frame: 2825
  start_stamp_ns: 1118847261400000000
  split: test
- index: 15
  start_frame: 2828
  start_stamp_ns: 1118847261700000000
  split: test
- index: 16
  start_frame: 2830
  start_stamp_ns: 1118847261900000000
  split: test
- index: 17
  start_frame: 2832
  start_stamp_ns: 1118847262100000000
  split: train
- index: 18
  start_frame: 2834
  start_stamp_ns: 1118847262300000000
  split: test
- index: 19
  start_frame: 2836
  start_stamp_ns: 1118847262500000000
  split: test
- index: 20
  start_frame: 2838
  start_stamp_ns: 1118847262700000000
  split: train
- index: 21
  start_frame: 2840
  start_stamp_ns: 1118847262900000000
  split: train
- index: 22
  start_frame: 2842
  start_stamp_ns: 1118847263100000000
  split: train
- index: 23
  start_frame: 2844
  start_stamp_ns: 1118847263300000000
  split: train
- index: 24
  start_frame: 2846
  start_stamp_ns: 1118847263500000000
  split: test
- index: 25
  start_frame: 2849
  start_stamp_ns: 1118847263800000000
  split: train
- index: 26
  start_frame: 2851
  start_stamp_ns: 1118847264000000000
  split: train
- index: 27
  start_frame: 2853
  start_stamp_ns: 1118847264200000000
  split: train
- index: 28
  start_frame: 2855
  start_stamp_ns: 1118847264400000000
  split: train
- index: 29
  start_frame: 2857
  start_stamp_ns: 1118847264600000000
  split: train
- index: 30
  start_frame: 2859
  start_stamp_ns: 1118847264800000000
  split: train
- index: 31
  start_frame: 2861
  start_stamp_ns: 1118847265000000000
  split: test
- index: 32
  start_frame: 2863
  start_stamp_ns: 1118847265200000000
  split: train
- index: 33
  start_frame: 2865
  start_stamp_ns: 1118847265400000000
  split: train
- index: 34
  start_frame: 2867
  start_stamp_ns: 1118847265600000000
  split: train
- index: 35
  start_frame: 2870
  start_stamp_ns: 1118847265900000000
  split: test
- index: 36
  start_frame: 2872
  start_stamp_ns: 1118847266100000000
  split: train
- index: 37
  start_frame: 2874
  start_stamp_ns: 1118847266300000000
  split: train
- index: 38
  start_frame: 2876
  start_stamp_ns: 1118847266500000000
  split: train
- index: 39
  start_frame: 2878
  start_stamp_ns: 1118847266700000000
  split: test
- index: 40
  start_frame: 2880
  start_stamp_ns: 1118847266900000000
  split: train
- index: 41
  start_frame: 2882
  start_stamp_ns: 1118847267100000000
  split: test
- index: 42
  start_frame: 2884
  start_stamp_ns: 1118847267300000000
  split: train
- index: 43
  start_frame: 2886
  start_stamp_ns: 1118847267500000000
  split: test
- index: 44
  start_frame: 2888
  start_stamp_ns: 1118847267700000000
  split: train
- index: 45
  start_frame: 2891
  start_stamp_ns: 1118847268000000000
  split: train
- index: 46
  start_frame: 2893
  start_stamp_ns: 1118847268200000000
  split: train
- index: 47
  start_frame: 2895
  start_stamp_ns: 1118847268400000000
  split: test
- index: 48
  start_frame: 2897
  start_stamp_ns: 1118847268600000000
  split: train
- index: 49
  start_frame: 2899
  start_stamp_ns: 1118847268800000000
  split: train
seed: 0
counts:
  messages: 134
  scenes: 50
  scenes_wanted: 50
  usable_starts: 104
  train: 35
  test: 15
  rows:
    ego: 134
    object: 134
    lead_target: 124
    lead_origin: 0
  others: 0
assumptions:
  size_assumed_vehicle_ids:
  - 1002
  - 1003
  - 1022
  assumed_length_m: 4.8
  assumed_width_m: 1.9
format: comm_planner.pair/1
topic: /scene_state
msgtype: comm_planner_msgs/msg/SceneState
type_hash: RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
digests:
  S008.mcap: 323d1740b49dbd157a42b6986bccedc27fa2014cded3787a0386d6eaf83d35dc
