# yaml-language-server: $schema=./schema.json
name: service_offset
description: >
  The offset between a line's two directions chosen with the run curves
  (pipeline.optimize.timetable): the first five stations of the Beijing
  Yizhuang line of line_peak_hour (S1-S5, 8.3 km; the whole line's seven
  substations in the circuit, those at S1, S3 and S5 nearest), two trains
  each way six minutes apart, 30 s at every stop. The down pattern's first departure is free in [0, 360] s, its
  second train moving with it; searched from three starting offsets
  (docs/model.md sec. 7).
base: base/yizhuang_line.yaml
open_data:
  track: ../data/ttobench/tracks/CN_Songjiazhuang_Yizhuang.json
  train: ../data/ttobench/trains/CN_Beijing_Subway.json
trains: []
services:
  - name: up
    stations: [S1, S2, S3, S4, S5]
    first_departure_s: 0.0
    headway_s: 360.0
    count: 2
    dwell_s: 30.0
    section_run_times_s: [175.0, 100.0, 150.0, 130.0]
  - name: down
    stations: [S5, S4, S3, S2, S1]
    first_departure_s: {earliest_s: 0.0, latest_s: 360.0, start_s: 180.0}
    headway_s: 360.0
    count: 2
    dwell_s: 30.0
    section_run_times_s: [130.0, 150.0, 100.0, 175.0]

optimizer:
  max_iterations: 3000
  departure_scan_s: 30.0

sweep:
  grid:
    services[1].first_departure_s.start_s: [60.0, 180.0, 300.0]
