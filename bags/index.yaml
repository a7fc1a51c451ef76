format: comm_planner.bag_index/1
seed: 0
inputs:
- ngsim
rows_read: 8070
pairs:
- pair_id: S001
  kind: discretionary
  scenes: 50
  messages: 151
  period: 0750am-0805am
  ego_id: 124
  object_id: 125
- pair_id: S002
  kind: discretionary
  scenes: 50
  messages: 151
  period: 0750am-0805am
  ego_id: 115
  object_id: 104
- pair_id: S008
  kind: discretionary
  scenes: 50
  messages: 134
  period: 0750am-0805am
  ego_id: 1003
  object_id: 1022
- pair_id: S019
  kind: discretionary
  scenes: 50
  messages: 151
  period: 0750am-0805am
  ego_id: 2737
  object_id: 2753
- pair_id: S022
  kind: discretionary
  scenes: 50
  messages: 147
  period: 0805am-0820am
  ego_id: 509
  object_id: 516
- pair_id: S023
  kind: discretionary
  scenes: 50
  messages: 151
  period: 0820am-0835am
  ego_id: 1377
  object_id: 1380
rejects:
  'not used: row in no pair (outside the windows, or beyond 100 m of the ego)': 5725
  'repaired: time_headway 9999.99 sentinel -> inf': 9
