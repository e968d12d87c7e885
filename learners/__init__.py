"""Pure math of assistance: scene data, features, goal prediction, arbitration, the robot's
P policies, the assistance tick (assistance.py), cost learning and trajectory optimisation.
No I/O: nothing here imports Zenoh, SQLite or PyBullet."""
