# Twenty-four QCars with different grid resolution r and scan rate T map the campus (60 m x
# 40 m, three buildings joined by corridors, see sim/floorplans.py campus): the pipeline
# benchmark's heaviest case. qcar1..qcar12 drive campus_12qcars' routes; the others but qcar21
# (round the table in room C2) each follow one of them a few metres behind (or ahead)
# in the same lane and park elsewhere.
# Cars keep to the right-hand lane: y = 10.7 eastbound and y = 11.8 westbound in
# the corridor of buildings A and B, y = 30.9 / 31.8 in building C, x = 50.9 northbound and
# x = 49.6 southbound in the cross corridor of building B, x = 11.3 / 10.2 in link AC.
name: campus_24qcars
seed: 29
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
  - {name: qcar13, start: [55.0, 11.8, 3.14159], slam: {r: 12, T: 2.0},   # behind qcar1
     route: [[3.0, 11.8], [3.0, 9.0], [4.5, 8.2]]}
  - {name: qcar14, start: [36.0, 31.8, 3.14159], slam: {r: 20, T: 2.5},   # behind qcar2
     route: [[10.2, 31.8], [10.2, 24.5], [10.6, 21.0], [18.8, 20.0], [20.9, 20.0]]}
  - {name: qcar15, start: [40.0, 11.8, 3.14159], slam: {r: 16, T: 2.0},   # behind qcar3
     route: [[5.0, 11.8], [5.0, 13.8], [1.4, 14.0], [1.4, 16.6]]}
  - {name: qcar16, start: [6.0, 10.7, 0.0], slam: {r: 10, T: 1.66},       # ahead of qcar4
     route: [[10.0, 10.7], [10.0, 8.3], [9.4, 4.2], [14.0, 4.0], [16.6, 4.0], [17.2, 6.4],
             [17.3, 8.8], [15.2, 9.1]]}
  - {name: qcar17, start: [19.0, 10.7, 0.0], slam: {r: 25, T: 2.5},       # behind qcar5
     route: [[43.0, 10.7], [43.0, 8.6], [40.2, 8.9]]}
  - {name: qcar18, start: [3.0, 10.7, 0.0], slam: {r: 10, T: 2.5},        # behind qcar6
     route: [[42.0, 10.7], [42.0, 13.8], [39.4, 14.2]]}
  - {name: qcar19, start: [18.0, 30.9, 0.0], slam: {r: 16, T: 1.66},      # behind qcar7
     route: [[50.2, 30.9], [49.6, 29.2], [49.6, 25.8], [50.6, 25.0], [52.8, 25.0], [53.2, 27.0]]}
  - {name: qcar20, start: [26.0, 11.8, 3.14159], slam: {r: 20, T: 2.0},   # behind qcar8
     route: [[12.0, 11.8], [12.0, 13.4], [11.3, 15.5], [11.3, 30.4], [12.5, 31.6], [12.5, 33.8],
             [13.8, 35.6]]}
  - {name: qcar21, start: [26.6, 38.6, 3.14159], slam: {r: 25, T: 1.66},  # round room C2
     route: [[18.2, 38.6], [17.2, 34.5], [19.5, 33.9], [27.0, 33.5]]}
  - {name: qcar22, start: [50.9, 18.0, 1.5708], slam: {r: 12, T: 2.5},    # ahead of qcar10
     route: [[50.9, 29.5], [50.6, 31.8], [43.0, 31.8], [43.0, 34.0], [40.8, 34.0]]}
  - {name: qcar23, start: [33.0, 30.9, 0.0], slam: {r: 20, T: 1.66},      # behind qcar11
     route: [[50.2, 30.9], [49.6, 29.2], [49.6, 11.8], [20.0, 11.8]]}
  - {name: qcar24, start: [12.0, 16.5, -1.5708], slam: {r: 16, T: 2.5},   # behind qcar12
     route: [[12.0, 11.4], [13.0, 10.7], [56.5, 10.7]]}
merge: {method: feature, topology: graph, every: 15}
