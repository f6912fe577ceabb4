# Six QCars in the warehouse (shelf rows repeat): the merging graph over many maps; the
# pipeline benchmark's heavy case. Cars meeting in an aisle keep to their own lane (y = 1.5
# eastbound and y = 2.3 westbound in the south aisle; y = 4.4 eastbound and y = 5.3 westbound
# between the first two rows), so nobody meets head-on.
name: warehouse_6qcars
seed: 17
duration: 90
world: {floorplan: warehouse}
robots:
  - {name: qcar1, start: [2.5, 1.5, 0.0], slam: {r: 20, T: 2.5},
     route: [[15, 1.5], [15, 5.3], [3.5, 5.3], [1.2, 7.0], [1.2, 13.9], [15, 13.9]]}
  - {name: qcar2, start: [27.5, 17.8, 3.14159], slam: {r: 16, T: 2.0},
     route: [[15, 17.8], [15, 13.9], [26, 13.9], [27.5, 13], [26, 11.5], [26, 9], [29, 6], [29, 3], [28.5, 2.3], [20, 2.3]]}
  - {name: qcar3, start: [15.0, 10.4, 1.5708], slam: {r: 10, T: 2.5},
     route: [[15, 13.9], [2.5, 13.9], [2.5, 7.9], [15, 7.9], [15, 1.5], [27.5, 1.5]]}
  - {name: qcar4, start: [2.5, 10.0, 0.0], slam: {r: 25, T: 1.66},
     route: [[2.5, 16.5], [15, 16.5], [15, 10.4], [26, 10.4], [25.8, 5.4], [16, 4.9]]}
  - {name: qcar5, start: [27.5, 1.5, 1.5708], slam: {r: 20, T: 2.0},
     route: [[29, 3], [29, 6], [26, 7.9], [15, 7.9], [15, 10.4], [2.5, 10.4], [2.5, 4.0]]}
  - {name: qcar6, start: [9.5, 2.3, 3.14159], slam: {r: 12, T: 2.5},
     route: [[2.2, 2.3], [2.2, 4.4], [15, 4.4], [15, 10.9], [25.5, 10.9], [26, 11.5], [27.5, 13], [27.5, 17]]}
merge: {method: feature, topology: graph, every: 15}
