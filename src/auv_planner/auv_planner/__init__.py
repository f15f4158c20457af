"""Energy-optimal SE(3) planner: Pontryagin extremals, Lie group integrator, shooting and time law."""
