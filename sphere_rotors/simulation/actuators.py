"""The rotor actuator kinds of the robot's MJCF model (apart from MuJoCo, so that the settings,
read before MuJoCo is imported, can offer them as choices)."""

#: An integrated-velocity servo (``intvelocity``) or a plain velocity servo (``velocity``).
ACTUATOR_TYPES = ("intvelocity", "velocity")
