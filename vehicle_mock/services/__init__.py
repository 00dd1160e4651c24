"""The vehicle's MAVLink services, each over the :class:`~vehicle_mock.vehicle.MockVehicle`
that composes them: streams (what is due on each link), encoders (state -> messages),
setpoints, commands, parameters and the small protocols (mission, MAVFTP, TIMESYNC, PING)."""
