"""Layer 2, MuJoCo: the robot, playback, checks and gates, closed loop, and the pipeline of one
scenario (it writes nothing). Imports only the planning layer."""
