"""GAE(lambda) advantages and TD(lambda) returns of a rollout (the PPO loop's)."""
from __future__ import annotations

import torch


def gae(rewards, values, next_values, terminated, done, gamma: float, lam: float):
    """Advantages and TD(lambda) returns (T, N) of a rollout.

    values[t] = V(s_t); next_values[t] = V(s_{t+1}) of the observation that followed step t --
    for a finished episode its final observation, not the next episode's first. terminated: no
    bootstrap (the value after a fall is 0); done = terminated | truncated: the recursion stops
    at an episode's end, and a truncated step still bootstraps with its final observation's value.
    """
    T = rewards.shape[0]
    not_term = 1.0 - terminated.to(rewards.dtype)
    not_done = 1.0 - done.to(rewards.dtype)
    delta = rewards + gamma * next_values * not_term - values
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(T)):
        last = delta[t] + gamma * lam * not_done[t] * last
        adv[t] = last
    return adv, adv + values
