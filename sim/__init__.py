"""The simulated side: PyBullet world, scene drawing, simulated users, episodes, the study
and a Gym env (`import sim.env` registers it). Importing this package imports no PyBullet:
sim/world.py does, when it is imported."""
