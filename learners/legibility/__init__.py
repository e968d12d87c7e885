"""How a user reads the robot's motion: the observer model, the belief over it, queries, legible
motion and its playback by the arm."""
