"""Training the user: how intent-transparent their motion was, and the feedback after each
episode."""
