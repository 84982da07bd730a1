"""Regression checks: re-render sessions off screen and compare them with baselines."""
