# depot_real_map without routes: two QCars explore the nav2 depot hall (30 m x 15 m, 5 cm
# cells, a real map_server map read from ../shared/data; the path is relative to this file),
# coordinated on the merged global map, until it covers 95 % of the free space.
name: depot_explore
seed: 5
duration: 240
world: {map: ../../../shared/data/maps/depot.yaml}
robots:
  - name: qcar1
    start: [2.0, 1.3, 0.0]
    route: explore
    slam: {r: 20, T: 2.5}
  - name: qcar2
    start: [28.5, 14.2, 3.14159]
    route: explore
    slam: {r: 20, T: 2.0}
merge: {method: feature, every: 15}
explore: {until_coverage: 0.95}
