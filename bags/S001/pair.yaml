pair_id: S001
kind: discretionary
source:
  format: pair-extract
  files:
  - pairs.csv
  - tracks.csv.gz
  site: us-101
  layout: us-101
  period: 0750am-0805am
  ego_id: 124
  object_id: 125
  lead_target_id: -1
  lead_origin_id: -1
  origin_lane: 4
  target_lane: 3
  direction: left
  cross_frame: 465
  frames:
  - 365
  - 515
  ambiguous: false
  notes: ''
window:
  start_frame: 365
  end_frame: 515
  cross_frame: 465
  cross_index: 100
  pre_s: 10.0
  post_s: 5.0
  n_frames: 151
  start_stamp_ns: 1118847015400000000
  end_stamp_ns: 1118847030400000000
road:
  origin_center_y_m: 12.58
  target_center_y_m: 9.16
  lane_width_m: 3.5
  origin_lane_end_x_m: .inf
  target_lane_end_x_m: .inf
  lane_end_source: through lanes
scenes:
- index: 0
  start_frame: 365
  start_stamp_ns: 1118847015400000000
  split: test
- index: 1
  start_frame: 367
  start_stamp_ns: 1118847015600000000
  split: test
- index: 2
  start_frame: 370
  start_stamp_ns: 1118847015900000000
  split: train
- index: 3
  start_frame: 372
  start_stamp_ns: 1118847016100000000
  split: train
- index: 4
  start_frame: 375
  start_stamp_ns: 1118847016400000000
  split: train
- index: 5
  start_frame: 377
  start_stamp_ns: 1118847016600000000
  split: train
- index: 6
  start_frame: 380
  start_stamp_ns: 1118847016900000000
  split: train
- index: 7
  start_frame: 382
  start_stamp_ns: 1118847017100000000
  split: test
- index: 8
  start_frame: 385
  start_stamp_ns: 1118847017400000000
  split: train
- index: 9
  start_frame: 387
  start_stamp_ns: 1118847017600000000
  split: train
- index: 10
  start_frame: 389
  start_stamp_ns: 1118847017800000000
  split: train
- index: 11
  start_frame: 392
  start_stamp_ns: 1118847018100000000
  split: test
- index: 12
  start_frame: 394
  start_stamp_ns: 1118847018300000000
  split: test
- index: 13
  start_frame: 397
  start_stamp_ns: 1118847018600000000
  split: train
- index: 14
  start_frame: 399
  start_stamp_ns: 1118847018800000000
  split: train
- index: 15
  start_frame: 402
  start_stamp_ns: 1118847019100000000
  split: train
- index: 16
  start_frame: 404
  start_stamp_ns: 1118847019300000000
  split: test
- index: 17
  start_frame: 407
  start_stamp_ns: 1118847019600000000
  split: test
- index: 18
  start_frame: 409
  start_stamp_ns: 1118847019800000000
  split: test
- index: 19
  start_frame: 412
  start_stamp_ns: 1118847020100000000
  split: train
- index: 20
  start_frame: 414
  start_stamp_ns: 1118847020300000000
  split: train
- index: 21
  start_frame: 416
  start_stamp_ns: 1118847020500000000
  split: test
- index: 22
  start_frame: 419
  start_stamp_ns: 1118847020800000000
  split: train
- index: 23
  start_frame: 421
  start_stamp_ns: 1118847021000000000
  split: train
- index: 24
  start_frame: 424
  start_stamp_ns: 1118847021300000000
  split: train
- index: 25
  start_frame: 426
  start_stamp_ns: 1118847021500000000
  split: train
- index: 26
  start_frame: 429
  start_stamp_ns: 1118847021800000000
  split: test
- index: 27
  start_frame: 431
  start_stamp_ns: 1118847022000000000
  split: train
- index: 28
  start_frame: 434
  start_stamp_ns: 1118847022300000000
  split: test
- index: 29
  start_frame: 436
  start_stamp_ns: 1118847022500000000
  split: test
- index: 30
  start_frame: 438
  start_stamp_ns: 1118847022700000000
  split: train
- index: 31
  start_frame: 441
  start_stamp_ns: 1118847023000000000
  split: train
- index: 32
  start_frame: 443
  start_stamp_ns: 1118847023200000000
  split: train
- index: 33
  start_frame: 446
  start_stamp_ns: 1118847023500000000
  split: train
- index: 34
  start_frame: 448
  start_stamp_ns: 1118847023700000000
  split: test
- index: 35
  start_frame: 451
  start_stamp_ns: 1118847024000000000
  split: test
- index: 36
  start_frame: 453
  start_stamp_ns: 1118847024200000000
  split: train
- index: 37
  start_frame: 456
  start_stamp_ns: 1118847024500000000
  split: train
- index: 38
  start_frame: 458
  start_stamp_ns: 1118847024700000000
  split: train
- index: 39
  start_frame: 461
  start_stamp_ns: 1118847025000000000
  split: train
- index: 40
  start_frame: 463
  start_stamp_ns: 1118847025200000000
  split: train
- index: 41
  start_frame: 465
  start_stamp_ns: 1118847025400000000
  split: train
- index: 42
  start_frame: 468
  start_stamp_ns: 1118847025700000000
  split: train
- index: 43
  start_frame: 470
  start_stamp_ns: 1118847025900000000
  split: train
- index: 44
  start_frame: 473
  start_stamp_ns: 1118847026200000000
  split: train
- index: 45
  start_frame: 475
  start_stamp_ns: 1118847026400000000
  split: train
- index: 46
  start_frame: 478
  start_stamp_ns: 1118847026700000000
  split: test
- index: 47
  start_frame: 480
  start_stamp_ns: 1118847026900000000
  split: train
- index: 48
  start_frame: 483
  start_stamp_ns: 1118847027200000000
  split: train
- index: 49
  start_frame: 485
  start_stamp_ns: 1118847027400000000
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
  - 124
  - 125
  assumed_length_m: 4.8
  assumed_width_m: 1.9
format: comm_planner.pair/1
topic: /scene_state
msgtype: comm_planner_msgs/msg/SceneState
type_hash: RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
digests:
  S001.mcap: 6b4b5bf1a0ecef3dcc53c1abbb0290c2c0607ff50e099a448daec8d3b4989d55
