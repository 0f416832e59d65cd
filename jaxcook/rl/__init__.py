"""Reinforcement learning: networks, PPO, partners, training loops."""
