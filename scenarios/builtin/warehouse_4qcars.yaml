# Four QCars in the warehouse's aisles (shelf rows repeat: a hard case for merging). In the
# south aisle eastbound cars keep to y = 1.5 and westbound ones to y = 2.3.
name: warehouse_4qcars
seed: 11
duration: 90
world: {floorplan: warehouse}
robots:
  - name: qcar1
    start: [2.5, 1.5, 0.0]
    route: [[15, 1.5], [15, 4.9], [3.5, 4.9], [2.5, 6.0], [2.5, 13.9], [15, 13.9]]
    slam: {r: 20, T: 2.5}
  - name: qcar2
    start: [27.5, 17.8, 3.14159]
    route: [[15, 17.8], [15, 13.9], [26, 13.9], [27.5, 13], [26, 11.5], [26, 9], [29, 6], [29, 3], [28.5, 2.3], [20, 2.3]]
    slam: {r: 16, T: 2.0}
  - name: qcar3
    start: [15.0, 10.4, 1.5708]
    route: [[15, 13.9], [2.5, 13.9], [2.5, 7.9], [15, 7.9], [15, 1.5], [27.5, 1.5]]
    slam: {r: 10, T: 2.5}
  - name: qcar4
    start: [2.5, 10.0, 0.0]
    route: [[2.5, 16.5], [15, 16.5], [15, 10.4], [26, 10.4], [25.8, 5.4], [16, 4.9]]
    slam: {r: 25, T: 1.66}
merge: {method: feature, topology: graph, every: 15}
