"""Agents for cbf-gym: the CLF baseline, trivial reference policies and Stable-Baselines3 tooling.

``agents.policies`` needs only cbf_gym; ``agents.train`` and ``agents.evaluate`` with a saved model need
the ``rl`` extra (stable-baselines3, torch).
"""

from agents.policies import CLFPolicy, RandomPolicy, ZeroPolicy

__all__ = ["CLFPolicy", "RandomPolicy", "ZeroPolicy"]
