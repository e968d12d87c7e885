"""Pure math of assistance: features, goal prediction, arbitration, the robot's P.
No I/O: nothing here imports Zenoh, SQLite or PyBullet."""
