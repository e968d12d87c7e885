"""Pure math of assistance, one subpackage per avenue: base (scene data), intent (goal
prediction), motion (trajectory optimisation), legibility, assist (the assistance tick,
assist/assistance.py), costs (cost learning) and training. No I/O: nothing here imports
Zenoh, SQLite or PyBullet."""
