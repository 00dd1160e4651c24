"""study: in-process closed-loop comparisons of controllers on the plant.

Imports both ``offboard.control`` and ``vehicle_mock.plant``; neither imports it.
"""
