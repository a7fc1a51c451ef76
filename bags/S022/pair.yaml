pair_id: S022
kind: discretionary
source:
  format: pair-extract
  files:
  - pairs.csv
  - tracks.csv.gz
  site: us-101
  layout: us-101
  period: 0805am-0820am
  ego_id: 509
  object_id: 516
  lead_target_id: -1
  lead_origin_id: -1
  origin_lane: 5
  target_lane: 4
  direction: left
  cross_frame: 2421
  frames:
  - 2325
  - 2471
  ambiguous: false
  notes: ''
window:
  start_frame: 2325
  end_frame: 2471
  cross_frame: 2421
  cross_index: 96
  pre_s: 9.6
  post_s: 5.0
  n_frames: 147
  start_stamp_ns: 1118848074500000000
  end_stamp_ns: 1118848089100000000
road:
  origin_center_y_m: 16.03
  target_center_y_m: 12.58
  lane_width_m: 3.5
  origin_lane_end_x_m: .inf
  target_lane_end_x_m: .inf
  lane_end_source: through lanes
scenes:
- index: 0
  start_frame: 2325
  start_stamp_ns: 1118848074500000000
  split: train
- index: 1
  start_frame: 2327
  start_stamp_ns: 1118848074700000000
  split: test
- index: 2
  start_frame: 2330
  start_stamp_ns: 1118848075000000000
  split: train
- index: 3
  start_frame: 2332
  start_stamp_ns: 1118848075200000000
  split: test
- index: 4
  start_frame: 2334
  start_stamp_ns: 1118848075400000000
  split: train
- index: 5
  start_frame: 2337
  start_stamp_ns: 1118848075700000000
  split: train
- index: 6
  start_frame: 2339
  start_stamp_ns: 1118848075900000000
  split: train
- index: 7
  start_frame: 2342
  start_stamp_ns: 1118848076200000000
  split: test
- index: 8
  start_frame: 2344
  start_stamp_ns: 1118848076400000000
  split: test
- index: 9
  start_frame: 2346
  start_stamp_ns: 1118848076600000000
  split: train
- index: 10
  start_frame: 2349
  start_stamp_ns: 1118848076900000000
  split: train
- index: 11
  start_frame: 2351
  start_stamp_ns: 1118848077100000000
  split: train
- index: 12
  start_frame: 2353
  start_stamp_ns: 1118848077300000000
  split: train
- index: 13
  start_frame: 2356
  start_stamp_ns: 1118848077600000000
  split: train
- index: 14
  start_frame: 2358
  start_stamp_ns: 1118848077800000000
  split: train
- index: 15
  start_frame: 2361
  start_stamp_ns: 1118848078100000000
  split: train
- index: 16
  start_frame: 2363
  start_stamp_ns: 1118848078300000000
  split: train
- index: 17
  start_frame: 2365
  start_stamp_ns: 1118848078500000000
  split: train
- index: 18
  start_frame: 2368
  start_stamp_ns: 1118848078800000000
  split: train
- index: 19
  start_frame: 2370
  start_stamp_ns: 1118848079000000000
  split: test
- index: 20
  start_frame: 2372
  start_stamp_ns: 1118848079200000000
  split: train
- index: 21
  start_frame: 2375
  start_stamp_ns: 1118848079500000000
  split: train
- index: 22
  start_frame: 2377
  start_stamp_ns: 1118848079700000000
  split: train
- index: 23
  start_frame: 2379
  start_stamp_ns: 1118848079900000000
  split: train
- index: 24
  start_frame: 2382
  start_stamp_ns: 1118848080200000000
  split: train
- index: 25
  start_frame: 2384
  start_stamp_ns: 1118848080400000000
  split: train
- index: 26
  start_frame: 2387
  start_stamp_ns: 1118848080700000000
  split: test
- index: 27
  start_frame: 2389
  start_stamp_ns: 1118848080900000000
  split: test
- index: 28
  start_frame: 2391
  start_stamp_ns: 1118848081100000000
  split: test
- index: 29
  start_frame: 2394
  start_stamp_ns: 1118848081400000000
  split: test
- index: 30
  start_frame: 2396
  start_stamp_ns: 1118848081600000000
  split: train
- index: 31
  start_frame: 2398
  start_stamp_ns: 1118848081800000000
  split: train
- index: 32
  start_frame: 2401
  start_stamp_ns: 1118848082100000000
  split: train
- index: 33
  start_frame: 2403
  start_stamp_ns: 1118848082300000000
  split: train
- index: 34
  start_frame: 2405
  start_stamp_ns: 1118848082500000000
  split: test
- index: 35
  start_frame: 2408
  start_stamp_ns: 1118848082800000000
  split: train
- index: 36
  start_frame: 2410
  start_stamp_ns: 1118848083000000000
  split: train
- index: 37
  start_frame: 2413
  start_stamp_ns: 1118848083300000000
  split: train
- index: 38
  start_frame: 2415
  start_stamp_ns: 1118848083500000000
  split: test
- index: 39
  start_frame: 2417
  start_stamp_ns: 1118848083700000000
  split: train
- index: 40
  start_frame: 2420
  start_stamp_ns: 1118848084000000000
  split: train
- index: 41
  start_frame: 2422
  start_stamp_ns: 1118848084200000000
  split: test
- index: 42
  start_frame: 2424
  start_stamp_ns: 1118848084400000000
  split: test
- index: 43
  start_frame: 2427
  start_stamp_ns: 1118848084700000000
  split: train
- index: 44
  start_frame: 2429
  start_stamp_ns: 1118848084900000000
  split: test
- index: 45
  start_frame: 2432
  start_stamp_ns: 1118848085200000000
  split: train
- index: 46
  start_frame: 2434
  start_stamp_ns: 1118848085400000000
  split: train
- index: 47
  start_frame: 2436
  start_stamp_ns: 1118848085600000000
  split: train
- index: 48
  start_frame: 2439
  start_stamp_ns: 1118848085900000000
  split: train
- index: 49
  start_frame: 2441
  start_stamp_ns: 1118848086100000000
  split: test
seed: 0
counts:
  messages: 147
  scenes: 50
  scenes_wanted: 50
  usable_starts: 117
  train: 35
  test: 15
  rows:
    ego: 147
    object: 147
    lead_target: 0
    lead_origin: 0
  others: 0
assumptions:
  size_assumed_vehicle_ids:
  - 509
  - 516
  assumed_length_m: 4.8
  assumed_width_m: 1.9
format: comm_planner.pair/1
topic: /scene_state
msgtype: comm_planner_msgs/msg/SceneState
type_hash: RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
digests:
  S022.mcap: 329d3734db78e2930726495e737ffe8535f1b4d6d80ac777e0ba0fef46e37555
