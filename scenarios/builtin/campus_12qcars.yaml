# Twelve QCars with different grid resolution r and scan rate T map a campus (60 m x 40 m,
# three buildings joined by corridors, see sim/floorplans.py campus): each drives a stretch of
# the corridors the others drive too (overlap for merging), then tours rooms of its own and
# parks there; qcar9 drives a stretch and a junction only (when it toured room C2, which no
# other car maps, its map shared nothing but a corridor, which fits many places, and it was
# never merged: seeds 23, 1 and 2). Cars keep to the right-hand lane: y = 10.7 eastbound and
# y = 11.8 westbound in the corridor of buildings A and B, y = 30.9 / 31.8 in building C,
# x = 50.9 northbound and x = 49.6 southbound in the cross corridor of building B,
# x = 11.3 / 10.2 in link AC.
name: campus_12qcars
seed: 23
duration: 110
world: {floorplan: campus}
robots:
  - name: qcar1                      # B corridor west into A, round the table in AS1
    start: [46.0, 11.8, 3.14159]
    route: [[3.0, 11.8], [3.0, 9.0], [4.4, 7.0], [4.3, 2.4], [2.5, 1.3], [0.9, 2.8], [0.9, 6.5],
            [2.0, 8.3]]
    slam: {r: 20, T: 2.5}
  - name: qcar2                      # C corridor west, down link AC, room AN2
    start: [30.0, 31.8, 3.14159]
    route: [[10.2, 31.8], [10.2, 24.5], [10.6, 21.0], [18.8, 20.0], [20.9, 18.5], [20.6, 14.2],
            [14.0, 14.0], [10.2, 15.0], [9.6, 16.8]]
    slam: {r: 10, T: 2.0}
  - name: qcar3                      # link AB and A corridor west, room AN1
    start: [36.0, 11.8, 3.14159]
    route: [[5.0, 11.8], [5.0, 13.8], [1.4, 14.0], [1.4, 16.6], [6.3, 16.8], [6.3, 19.5],
            [1.5, 19.8], [1.4, 22.8], [4.6, 23.2]]
    slam: {r: 25, T: 1.66}
  - name: qcar4                      # round the table in AS1, then rooms AS2 and AS3
    start: [3.0, 8.3, -1.5708]
    route: [[4.4, 7.0], [4.3, 2.4], [2.5, 1.3], [0.9, 2.8], [0.9, 6.5], [2.2, 7.8], [3.0, 8.8],
            [3.0, 10.7], [10.0, 10.7], [10.0, 8.3], [9.4, 4.2], [14.0, 4.0], [16.6, 4.0],
            [17.2, 6.4], [20.5, 6.4], [20.3, 2.0]]
    slam: {r: 16, T: 2.0}
  - name: qcar5                      # link AB and B corridor east, rooms BS1, BS2
    start: [24.0, 10.7, 0.0]
    route: [[43.0, 10.7], [43.0, 8.2], [39.2, 7.2], [39.2, 1.6], [45.5, 1.5], [45.6, 5.0],
            [47.8, 5.0], [48.8, 6.05], [58.6, 6.05], [58.6, 3.55], [50.0, 3.55]]
    slam: {r: 12, T: 2.5}
  - name: qcar6                      # A and B corridors east, rooms BN1, BN2
    start: [14.0, 10.7, 0.0]
    route: [[42.0, 10.7], [42.0, 13.8], [47.6, 14.0], [47.6, 18.6], [42.0, 18.8], [41.0, 19.2],
            [41.0, 21.5], [47.5, 21.6], [47.7, 26.6], [43.5, 26.9]]
    slam: {r: 20, T: 1.66}
  - name: qcar7                      # C corridor east, down link BC, room BN3
    start: [24.0, 30.9, 0.0]
    route: [[50.2, 30.9], [49.6, 29.2], [49.6, 25.8], [50.6, 25.0], [52.8, 25.0], [55.8, 24.6],
            [55.8, 15.6], [58.6, 14.2], [58.8, 26.8], [56.0, 27.2]]
    slam: {r: 25, T: 2.5}
  - name: qcar8                      # A corridor west, up through AN2 and link AC, room C1
    start: [20.0, 11.8, 3.14159]
    route: [[12.0, 11.8], [12.0, 13.4], [11.3, 15.5], [11.3, 30.4], [12.5, 31.6], [12.5, 33.8],
            [10.5, 34.2], [6.5, 34.0], [6.5, 38.8], [1.0, 38.8], [1.0, 34.2], [2.5, 34.2]]
    slam: {r: 16, T: 2.5}
  - name: qcar9                      # C corridor west to link AC, parks in the link
    start: [40.0, 31.8, 3.14159]
    route: [[10.2, 31.8], [10.2, 26.0]]
    slam: {r: 10, T: 2.5}
  - name: qcar10                     # up the cross corridor and link BC, rooms C4, C3
    start: [50.9, 14.5, 1.5708]
    route: [[50.9, 29.5], [50.6, 31.8], [43.0, 31.8], [43.0, 34.0], [54.0, 34.0], [54.5, 35.8],
            [54.0, 38.5], [41.0, 38.6], [40.2, 36.2], [37.5, 36.0], [33.0, 36.5], [29.5, 38.6],
            [29.3, 34.3], [33.0, 34.0]]
    slam: {r: 20, T: 2.0}
  - name: qcar11                     # C corridor, down link BC and the cross corridor, then the
    start: [39.0, 30.9, 0.0]         # whole B, AB and A corridor west
    route: [[50.2, 30.9], [49.6, 29.2], [49.6, 11.8], [1.3, 11.8]]
    slam: {r: 12, T: 1.66}
  - name: qcar12                     # out of AN2, the whole A, AB and B corridor east
    start: [12.0, 14.0, -1.5708]
    route: [[12.0, 11.4], [13.0, 10.7], [59.0, 10.7]]
    slam: {r: 25, T: 2.0}
merge: {method: feature, topology: graph, every: 15}
