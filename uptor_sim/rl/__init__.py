"""Training learned planners in ``HumanNav-v0`` with Stable-Baselines3 (the optional ``rl`` extra)."""
