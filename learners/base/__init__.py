"""What every avenue stands on: rotations, goals and their grasp sets, the scene as data."""
