import numpy as np

from npfield_wb.footprint import preset
from npfield_wb.potential.grid_distance import GridDistance
from npfield_wb.sim.scenarios import generated_scenario


def test_generated_scenarios_are_seeded_and_clear_for_the_footprints_asked(robot):
    side = robot.footprint(preset("side"))
    cleared = 0
    for seed in range(12):
        plain = generated_scenario(seed)
        again = generated_scenario(seed)
        np.testing.assert_array_equal(plain.start, again.start)
        scenario = generated_scenario(seed, footprints=[side])
        poses = np.array([scenario.start, scenario.goal])
        distance, _ = GridDistance(scenario.grid).label(side, poses)
        assert distance.min() >= 0.1
        plain_distance, _ = GridDistance(plain.grid).label(
            side, np.array([plain.start, plain.goal])
        )
        cleared += plain_distance.min() < 0.1
    # Without the footprints some draws put the sideways arm into a wall at start or goal.
    assert cleared > 0
