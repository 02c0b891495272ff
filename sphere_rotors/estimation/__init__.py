"""State estimation between the sensors and the controller: an error-state Kalman filter on
SO(3) × R² with the gyro bias as a state (:mod:`.eskf`), and seeded sensor models at published
levels (:mod:`.sensors`). Pure numpy: no MuJoCo, no files (it may be run on the robot)."""
