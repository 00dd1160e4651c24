"""vehicle_mock: a SITL-style MAVLink vehicle around a sloshing, draining quadrotor plant.

Layout: ``plant`` (pure 6-DOF physics with tank and slosh; ``plant.vehicle_config``
the vehicle's physical description), ``autopilot`` (PX4 / ArduPilot personalities
over a pure core; ``autopilot.parameter_table`` the stack's parameters), ``services``
(the MAVLink protocols), ``vehicle`` (``MockVehicle``, composing them), ``geodesy``,
``runner`` (real-time / lockstep scheduling on asyncio), ``profile``, ``cli``
(``vehicle-mock``). See ``vehicle_mock/README.md``.
It may import ``offboard``'s frame and wire helpers; ``offboard`` never imports it.
"""
