"""Stable-Baselines3 training baselines for rise-formation-env (scripts; need the ``rl`` extra)."""
