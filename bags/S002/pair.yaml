pair_id: S002
kind: discretionary
source:
  format: pair-extract
  files:
  - pairs.csv
  - tracks.csv.gz
  site: us-101
  layout: us-101
  period: 0750am-0805am
  ego_id: 115
  object_id: 104
  lead_target_id: -1
  lead_origin_id: 116
  origin_lane: 2
  target_lane: 1
  direction: left
  cross_frame: 656
  frames:
  - 556
  - 706
  ambiguous: false
  notes: ''
window:
  start_frame: 556
  end_frame: 706
  cross_frame: 656
  cross_index: 100
  pre_s: 10.0
  post_s: 5.0
  n_frames: 151
  start_stamp_ns: 1118847034500000000
  end_stamp_ns: 1118847049500000000
road:
  origin_center_y_m: 5.77
  target_center_y_m: 2.1
  lane_width_m: 3.5
  origin_lane_end_x_m: .inf
  target_lane_end_x_m: .inf
  lane_end_source: through lanes
scenes:
- index: 0
  start_frame: 556
  start_stamp_ns: 1118847034500000000
  split: test
- index: 1
  start_frame: 558
  start_stamp_ns: 1118847034700000000
  split: train
- index: 2
  start_frame: 561
  start_stamp_ns: 1118847035000000000
  split: train
- index: 3
  start_frame: 563
  start_stamp_ns: 1118847035200000000
  split: test
- index: 4
  start_frame: 566
  start_stamp_ns: 1118847035500000000
  split: train
- index: 5
  start_frame: 568
  start_stamp_ns: 1118847035700000000
  split: test
- index: 6
  start_frame: 571
  start_stamp_ns: 1118847036000000000
  split: train
- index: 7
  start_frame: 573
  start_stamp_ns: 1118847036200000000
  split: train
- index: 8
  start_frame: 576
  start_stamp_ns: 1118847036500000000
  split: test
- index: 9
  start_frame: 578
  start_stamp_ns: 1118847036700000000
  split: train
- index: 10
  start_frame: 580
  start_stamp_ns: 1118847036900000000
  split: train
- index: 11
  start_frame: 583
  start_stamp_ns: 1118847037200000000
  split: train
- index: 12
  start_frame: 585
  start_stamp_ns: 1118847037400000000
  split: test
- index: 13
  start_frame: 588
  start_stamp_ns: 1118847037700000000
  split: train
- index: 14
  start_frame: 590
  start_stamp_ns: 1118847037900000000
  split: train
- index: 15
  start_frame: 593
  start_stamp_ns: 1118847038200000000
  split: train
- index: 16
  start_frame: 595
  start_stamp_ns: 1118847038400000000
  split: test
- index: 17
  start_frame: 598
  start_stamp_ns: 1118847038700000000
  split: test
- index: 18
  start_frame: 600
  start_stamp_ns: 1118847038900000000
  split: train
- index: 19
  start_frame: 603
  start_stamp_ns: 1118847039200000000
  split: test
- index: 20
  start_frame: 605
  start_stamp_ns: 1118847039400000000
  split: train
- index: 21
  start_frame: 607
  start_stamp_ns: 1118847039600000000
  split: train
- index: 22
  start_frame: 610
  start_stamp_ns: 1118847039900000000
  split: train
- index: 23
  start_frame: 612
  start_stamp_ns: 1118847040100000000
  split: train
- index: 24
  start_frame: 615
  start_stamp_ns: 1118847040400000000
  split: train
- index: 25
  start_frame: 617
  start_stamp_ns: 1118847040600000000
  split: train
- index: 26
  start_frame: 620
  start_stamp_ns: 1118847040900000000
  split: train
- index: 27
  start_frame: 622
  start_stamp_ns: 1118847041100000000
  split: train
- index: 28
  start_frame: 625
  start_stamp_ns: 1118847041400000000
  split: train
- index: 29
  start_frame: 627
  start_stamp_ns: 1118847041600000000
  split: train
- index: 30
  start_frame: 629
  start_stamp_ns: 1118847041800000000
  split: test
- index: 31
  start_frame: 632
  start_stamp_ns: 1118847042100000000
  split: train
- index: 32
  start_frame: 634
  start_stamp_ns: 1118847042300000000
  split: test
- index: 33
  start_frame: 637
  start_stamp_ns: 1118847042600000000
  split: train
- index: 34
  start_frame: 639
  start_stamp_ns: 1118847042800000000
  split: train
- index: 35
  start_frame: 642
  start_stamp_ns: 1118847043100000000
  split: train
- index: 36
  start_frame: 644
  start_stamp_ns: 1118847043300000000
  split: test
- index: 37
  start_frame: 647
  start_stamp_ns: 1118847043600000000
  split: test
- index: 38
  start_frame: 649
  start_stamp_ns: 1118847043800000000
  split: train
- index: 39
  start_frame: 652
  start_stamp_ns: 1118847044100000000
  split: train
- index: 40
  start_frame: 654
  start_stamp_ns: 1118847044300000000
  split: train
- index: 41
  start_frame: 656
  start_stamp_ns: 1118847044500000000
  split: train
- index: 42
  start_frame: 659
  start_stamp_ns: 1118847044800000000
  split: train
- index: 43
  start_frame: 661
  start_stamp_ns: 1118847045000000000
  split: train
- index: 44
  start_frame: 664
  start_stamp_ns: 1118847045300000000
  split: train
- index: 45
  start_frame: 666
  start_stamp_ns: 1118847045500000000
  split: test
- index: 46
  start_frame: 669
  start_stamp_ns: 1118847045800000000
  split: test
- index: 47
  start_frame: 671
  start_stamp_ns: 1118847046000000000
  split: test
- index: 48
  start_frame: 674
  start_stamp_ns: 1118847046300000000
  split: train
- index: 49
  start_frame: 676
  start_stamp_ns: 1118847046500000000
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
    lead_origin: 149
  others: 0
assumptions:
  size_assumed_vehicle_ids:
  - 104
  - 115
  - 116
  assumed_length_m: 4.8
  assumed_width_m: 1.9
format: comm_planner.pair/1
topic: /scene_state
msgtype: comm_planner_msgs/msg/SceneState
type_hash: RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
digests:
  S002.mcap: 578844f6ea2743dff9da5946e47b1ab4fc5b428ac9325d9ffea771301d4e0806
