"""Loop closures in a self-similar building: the warehouse's aisles look alike.

Session 9 (issue 13): qcar3 of warehouse_6qcars (r = 10) closed four loops one shelf row (3 m)
off, because the loop search window was two expected drifts wide (2 x 1.6 m): ATE 2.4-2.5 m on
seeds 17 and 0-4, and the merger could not place its bent map. With a window one drift wide it
closes no false loop (ATE 0.08-0.14 m). The real pipeline, one car, about a second a seed.
"""

import pytest

from fleetslam.scenarios.runner import run_scenario
from fleetslam.scenarios.schema import load_scenario


@pytest.mark.parametrize("seed", [17, 0])
def test_a_coarse_car_in_the_warehouse_closes_no_loop_one_aisle_off(tmp_path, seed):
    spec, path = load_scenario("warehouse_6qcars")
    robots = [r for r in spec.robots if r.name == "qcar3"]
    assert robots and robots[0].slam.r == 10  # the case this test is about
    alone = spec.model_copy(update={"robots": robots, "merge": None, "plan": None, "seed": seed})
    metrics = run_scenario(alone, tmp_path / "run", path.parent, record=False).metrics
    car = metrics["robots"]["qcar3"]
    assert car["distance_m"] > 40.0
    assert car["ate_rmse_m"] < 0.4  # one aisle off bends the map by metres
