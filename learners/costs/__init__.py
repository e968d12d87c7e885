"""Learning a user's cost weights online: max-margin planning, its candidates, the learning step
and the selection by evidence."""
