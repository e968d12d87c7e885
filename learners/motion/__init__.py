"""The arm's motion: kinematics in numpy and torch, the signed distance field, CHOMP."""
