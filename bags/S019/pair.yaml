pair_id: S019
kind: discretionary
source:
  format: pair-extract
  files:
  - pairs.csv
  - tracks.csv.gz
  site: us-101
  layout: us-101
  period: 0750am-0805am
  ego_id: 2737
  object_id: 2753
  lead_target_id: 2748
  lead_origin_id: 2732
  origin_lane: 3
  target_lane: 4
  direction: right
  cross_frame: 8420
  frames:
  - 8320
  - 8470
  ambiguous: false
  notes: ''
window:
  start_frame: 8320
  end_frame: 8470
  cross_frame: 8420
  cross_index: 100
  pre_s: 10.0
  post_s: 5.0
  n_frames: 151
  start_stamp_ns: 1118847810900000000
  end_stamp_ns: 1118847825900000000
road:
  origin_center_y_m: 9.16
  target_center_y_m: 12.58
  lane_width_m: 3.5
  origin_lane_end_x_m: .inf
  target_lane_end_x_m: .inf
  lane_end_source: through lanes
scenes:
- index: 0
  start_frame: 8320
  start_stamp_ns: 1118847810900000000
  split: train
- index: 1
  start_frame: 8322
  start_stamp_ns: 1118847811100000000
  split: test
- index: 2
  start_frame: 8325
  start_stamp_ns: 1118847811400000000
  split: test
- index: 3
  start_frame: 8327
  start_stamp_ns: 1118847811600000000
  split: train
- index: 4
  start_frame: 8330
  start_stamp_ns: 1118847811900000000
  split: train
- index: 5
  start_frame: 8332
  start_stamp_ns: 1118847812100000000
  split: train
- index: 6
  start_frame: 8335
  start_stamp_ns: 1118847812400000000
  split: train
- index: 7
  start_frame: 8337
  start_stamp_ns: 1118847812600000000
  split: test
- index: 8
  start_frame: 8340
  start_stamp_ns: 1118847812900000000
  split: train
- index: 9
  start_frame: 8342
  start_stamp_ns: 1118847813100000000
  split: train
- index: 10
  start_frame: 8344
  start_stamp_ns: 1118847813300000000
  split: test
- index: 11
  start_frame: 8347
  start_stamp_ns: 1118847813600000000
  split: train
- index: 12
  start_frame: 8349
  start_stamp_ns: 1118847813800000000
  split: train
- index: 13
  start_frame: 8352
  start_stamp_ns: 1118847814100000000
  split: train
- index: 14
  start_frame: 8354
  start_stamp_ns: 1118847814300000000
  split: train
- index: 15
  start_frame: 8357
  start_stamp_ns: 1118847814600000000
  split: train
- index: 16
  start_frame: 8359
  start_stamp_ns: 1118847814800000000
  split: train
- index: 17
  start_frame: 8362
  start_stamp_ns: 1118847815100000000
  split: train
- index: 18
  start_frame: 8364
  start_stamp_ns: 1118847815300000000
  split: test
- index: 19
  start_frame: 8367
  start_stamp_ns: 1118847815600000000
  split: train
- index: 20
  start_frame: 8369
  start_stamp_ns: 1118847815800000000
  split: test
- index: 21
  start_frame: 8371
  start_stamp_ns: 1118847816000000000
  split: train
- index: 22
  start_frame: 8374
  start_stamp_ns: 1118847816300000000
  split: train
- index: 23
  start_frame: 8376
  start_stamp_ns: 1118847816500000000
  split: train
- index: 24
  start_frame: 8379
  start_stamp_ns: 1118847816800000000
  split: test
- index: 25
  start_frame: 8381
  start_stamp_ns: 1118847817000000000
  split: test
- index: 26
  start_frame: 8384
  start_stamp_ns: 1118847817300000000
  split: train
- index: 27
  start_frame: 8386
  start_stamp_ns: 1118847817500000000
  split: test
- index: 28
  start_frame: 8389
  start_stamp_ns: 1118847817800000000
  split: train
- index: 29
  start_frame: 8391
  start_stamp_ns: 1118847818000000000
  split: train
- index: 30
  start_frame: 8393
  start_stamp_ns: 1118847818200000000
  split: train
- index: 31
  start_frame: 8396
  start_stamp_ns: 1118847818500000000
  split: train
- index: 32
  start_frame: 8398
  start_stamp_ns: 1118847818700000000
  split: train
- index: 33
  start_frame: 8401
  start_stamp_ns: 1118847819000000000
  split: train
- index: 34
  start_frame: 8403
  start_stamp_ns: 1118847819200000000
  split: train
- index: 35
  start_frame: 8406
  start_stamp_ns: 1118847819500000000
  split: test
- index: 36
  start_frame: 8408
  start_stamp_ns: 1118847819700000000
  split: test
- index: 37
  start_frame: 8411
  start_stamp_ns: 1118847820000000000
  split: train
- index: 38
  start_frame: 8413
  start_stamp_ns: 1118847820200000000
  split: train
- index: 39
  start_frame: 8416
  start_stamp_ns: 1118847820500000000
  split: test
- index: 40
  start_frame: 8418
  start_stamp_ns: 1118847820700000000
  split: train
- index: 41
  start_frame: 8420
  start_stamp_ns: 1118847820900000000
  split: train
- index: 42
  start_frame: 8423
  start_stamp_ns: 1118847821200000000
  split: train
- index: 43
  start_frame: 8425
  start_stamp_ns: 1118847821400000000
  split: train
- index: 44
  start_frame: 8428
  start_stamp_ns: 1118847821700000000
  split: test
- index: 45
  start_frame: 8430
  start_stamp_ns: 1118847821900000000
  split: train
- index: 46
  start_frame: 8433
  start_stamp_ns: 1118847822200000000
  split: test
- index: 47
  start_frame: 8435
  start_stamp_ns: 1118847822400000000
  split: test
- index: 48
  start_frame: 8438
  start_stamp_ns: 1118847822700000000
  split: train
- index: 49
  start_frame: 8440
  start_stamp_ns: 1118847822900000000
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
    lead_target: 151
    lead_origin: 151
  others: 0
assumptions:
  size_assumed_vehicle_ids:
  - 2732
  - 2737
  - 2748
  - 2753
  assumed_length_m: 4.8
  assumed_width_m: 1.9
format: comm_planner.pair/1
topic: /scene_state
msgtype: comm_planner_msgs/msg/SceneState
type_hash: RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
digests:
  S019.mcap: cb05a388bd83348e45f89c8e64cd6885f105a3070d4d97398b8efc8513d34835
