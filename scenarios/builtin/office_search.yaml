# The image-stitching paper's target search (its section 4.2): three QCars map the office as in
# office_3qcars, then seven searchers with other lidars (no SLAM of their own) are localized by
# the central node on the global map and search for a target with the improved PSO.
name: office_search
seed: 7
duration: 500
world: {floorplan: office}
robots:
  # the mapping part of office_3qcars
  - name: qcar1                      # corridor west -> east, then round the bench in N3
    start: [2.0, 8.75, 0.0]
    route: [[15, 8.75], [26.5, 8.75], [27, 12.5], [28.5, 13], [28.5, 17], [20.5, 17],
            [20.5, 13], [21, 11.5], [20.5, 9.75], [10, 9.75]]
    speed: 0.8
    lidar: {rate: 10, beams: 800, max_range: 12.0, range_noise: 0.01, dropout: 0.0}
    slam: {r: 10, T: 2.5}
  - name: qcar2                      # corridor east -> west, round the box in N2, then N1
    start: [28.0, 9.75, 3.14159]
    route: [[15, 9.75], [15, 12], [12.5, 14.5], [12.5, 19], [17.5, 19], [17.5, 14.5], [15, 12],
            [15, 9.75], [3, 9.75], [3, 12.5], [4.5, 16], [3, 18.5], [1, 16], [1.5, 12.5],
            [3, 12.5], [3, 9.75]]
    speed: 0.8
    lidar: {rate: 10, beams: 800, max_range: 12.0, range_noise: 0.01, dropout: 0.0}
    slam: {r: 20, T: 2.0}
  - name: qcar3                      # S1 -> corridor -> S2 -> S3 -> corridor -> S4 -> corridor
    start: [3.0, 5.5, 0.0]
    route: [[5, 7], [5, 8.75], [9.5, 8.75], [9.5, 6.5], [10.5, 3], [15, 3], [17, 3.9],
            [20, 6.5], [20, 8.75], [25, 8.75], [25, 6], [27.5, 4], [25, 2], [24.5, 6],
            [25, 9.75], [12, 9.75]]
    speed: 0.8
    lidar: {rate: 10, beams: 800, max_range: 12.0, range_noise: 0.01, dropout: 0.0}
    slam: {r: 25, T: 1.66}
merge: {method: feature, every: 10}
search:
  target: [28.0, 18.0]               # in N3's north-east corner: far from every searcher
  detect_range: 1.5
  after: 100                         # s: the mapping routes are driven by then
  algorithm: pso
  robots:                            # parked off the mapping routes; 8 m and 6 m lidars, fewer beams
    - {name: s1, start: [6.8, 6.8, -2.3], lidar: {beams: 360, max_range: 8.0}}
    - {name: s2, start: [12.0, 1.2, 1.57], lidar: {beams: 360, max_range: 8.0}}
    - {name: s3, start: [12.0, 4.5, 0.0], lidar: {beams: 400, max_range: 6.0}}
    - {name: s4, start: [7.5, 15.0, 0.0], lidar: {beams: 400, max_range: 6.0}}
    - {name: s5, start: [8.5, 17.5, -1.57], lidar: {beams: 360, max_range: 8.0}}
    - {name: s6, start: [16.0, 6.5, 0.0], lidar: {beams: 400, max_range: 6.0}}
    - {name: s7, start: [9.5, 14.0, 1.57], lidar: {beams: 360, max_range: 8.0}}
