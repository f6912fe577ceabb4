# Faults and bad conditions (issue 7): the run keeps going, the merger must not accept a wrong
# transform, and metrics.json says what happened (robots.<name> and events).
name: office_faults
seed: 13
duration: 100
world: {floorplan: office}
robots:
  - name: qcar1                      # a noisier scanner with dropout bursts (2 s blind every 15 s)
    start: [2.0, 8.75, 0.0]
    route: [[15, 8.75], [26.5, 8.75], [27, 12.5], [28.5, 13], [28.5, 17], [20.5, 17]]
    lidar: {range_noise: 0.03, dropout: 0.05}
    slam: {r: 20, T: 2.5}
    faults: {dropout_bursts: {every: 15, duration: 2, first: 5}}
  - name: qcar2                      # its link is lost at 50 s: the merger keeps its last map
    start: [28.0, 9.75, 3.14159]
    route: [[15, 9.75], [15, 12], [12.5, 14.5], [12.5, 19], [17.5, 19], [17.5, 14.5], [15, 12],
            [15, 9.75], [3.5, 9.75]]
    slam: {r: 16, T: 2.0}
    faults: {link_lost_at: 50}
  - name: qcar3                      # its map updates arrive 15 s late
    start: [3.0, 5.5, 0.0]
    route: [[5, 7], [5, 8.75], [9.5, 8.75], [9.5, 6.5], [10.5, 3], [15, 3], [17, 3.9], [20, 6.5],
            [20, 8.75], [24.5, 8.75]]
    slam: {r: 10, T: 2.5}
    faults: {map_delay: 15}
  - name: qcar4                      # drives into the S4 wall, then is kidnapped to N1 at 40 s
    start: [25.0, 4.0, 1.5708]
    route: [[25, 6.0], [27.5, 6.0], [30.0, 6.0]]    # the last point is on the wall
    slam: {r: 20, T: 2.5}
    faults: {kidnap: {at: 40, to: [3.0, 16.0, 0.0]}}
merge: {method: feature, every: 10}
