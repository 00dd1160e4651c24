"""Real PX4 / ArduPilot SITL firmware flying the plant (the firmware is the autopilot).

``locate`` finds a build and guards the network namespace, ``sensors`` and
``airframe`` turn plant states into sensor readings and firmware outputs into
rotor commands (pure), ``px4_bridge`` / ``ardupilot_bridge`` are the lockstep
simulator interfaces, ``launch`` starts the firmware, ``session`` ties one
vehicle together and ``cli`` is ``vehicle-mock --firmware``. See docs/firmware.md.
"""
