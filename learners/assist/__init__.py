"""The assistance tick and its parts: the robot's P policies (straight, optimised, legible),
arbitration, adaptive arbitration."""
