"""Environments for salnet experiments (grid world navigation, grasp simulation)."""
