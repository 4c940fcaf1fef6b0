name: lane_change_stall
description: a vehicle ahead in the ego lane stalls, a blockade closes the neighbour lane further on
events:
  - {type: spawn_vehicle, time_s: 0.0, route: ["1.1.2->1.1.3", "1.1.3->1.1.4", "1.1.4->1.1.5"], station_m: 5.0, speed_mps: 6.0}
  - {type: stall_vehicle, time_s: 4.0, vehicle_id: 5}
  - {type: blockade, time_s: 0.0, edge: "1.2.6->1.2.7", station_m: 20.0, length_m: 2.0}
  - {type: pause, time_s: 10.0}
  - {type: resume, time_s: 14.0}
