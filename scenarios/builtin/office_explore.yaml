# office_3qcars without routes: the three QCars (same r and T) explore the office on their own,
# frontier by frontier, coordinated by the central node on the merged global map, until it
# covers 95 % of the free space.
name: office_explore
seed: 7
duration: 300
world: {floorplan: office}
robots:
  - name: qcar1
    start: [2.0, 8.75, 0.0]
    route: explore
    speed: 0.8
    lidar: {rate: 10, beams: 800, max_range: 12.0, range_noise: 0.01, dropout: 0.0}
    slam: {r: 10, T: 2.5}
  - name: qcar2
    start: [28.0, 9.75, 3.14159]
    route: explore
    speed: 0.8
    lidar: {rate: 10, beams: 800, max_range: 12.0, range_noise: 0.01, dropout: 0.0}
    slam: {r: 20, T: 2.0}
  - name: qcar3
    start: [3.0, 5.5, 0.0]
    route: explore
    speed: 0.8
    lidar: {rate: 10, beams: 800, max_range: 12.0, range_noise: 0.01, dropout: 0.0}
    slam: {r: 25, T: 1.66}
merge: {method: feature, every: 10}
explore: {until_coverage: 0.95}
