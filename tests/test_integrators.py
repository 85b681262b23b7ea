import math

import numpy as np

from plant_node.integrators import heun_step
from plant_node.plant import Plant, PlantParams


def test_heun_is_second_order_on_a_known_problem():
    # x' = -x + sin(t) as an autonomous system [x, t]; exact solution known.
    def f(s):
        return (-s[0] + math.sin(s[1]), 1.0)

    def exact(t):
        return 1.5 * math.exp(-t) + 0.5 * (math.sin(t) - math.cos(t))

    errors = []
    for n in (50, 100, 200, 400):
        h = 2.0 / n
        s = (1.0, 0.0)
        for _ in range(n):
            s = heun_step(f, s, h)
        errors.append(abs(s[0] - exact(2.0)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.1), orders


def test_plant_step_converges_at_second_order():
    """The whole 16-state plant (in its linear regime, no limit active) against a fine reference."""

    def run(dt, t_end=0.4):
        plant = Plant(PlantParams(dt_s=dt))
        x = plant.initial_state()
        for k in range(int(round(t_end / dt))):
            t = k * dt
            x = plant.step(x, (math.radians(0.2) * math.sin(8 * t), math.radians(0.2) * math.cos(5 * t)))
        return np.array(x)

    reference = run(0.001 / 32)
    errors = [np.abs(run(dt) - reference).max() for dt in (0.004, 0.002, 0.001)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 1.8), orders
