"""Reading the user's intent: trajectory features and cost-to-go, goal prediction (eq. 2),
replaying recorded input through predictors, and scoring them."""
