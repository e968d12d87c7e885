"""The services (services/registry.py: robot, assist, goal-learner), the store they keep,
and what they share: the node every service is, the bus, the supervisor."""
