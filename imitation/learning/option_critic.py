"""The option-critic's update (Bacon et al. 2017, adapted to continuous actions as the
supplement's E.5 does; Table 9): the one home of its losses, which the PPO loop calls through
the policy's ``rollout_loss`` instead of PPO's clipped objective (``ppo.run_ppo``).

For a step (s, g, option w, action a, reward r, next observation s', g') of a rollout:

- the critic Q_Omega(s, g, w) learns the one-step target
  G = r + gamma * U(s', g', w), U = (1 - beta_w(s')) Q_Omega(s', g', w) + beta_w(s') max_w' Q_Omega(s', g', w')
  (the option's value upon arrival; U = 0 after a fall), loss 0.5 (Q_Omega(s, g, w) - G)^2;
- the intra-option policy pi_w(a | s) follows -log pi_w(a | s) (G - Q_Omega(s, g, w)) (the
  intra-option policy gradient with Q_Omega(s, g, w) as the baseline);
- the termination beta_w follows beta_w(s') (Q_Omega(s', g', w) - V_Omega(s', g') + xi) with
  V_Omega the max over options (the termination gradient; xi, the termination cost, 0.01 in
  Table 9, makes ending an option cost a little, so options last), none after a fall.

The targets and advantages are constants (no gradient through them); the same minibatch's
networks give them (no target network: our choice, as in Bacon et al.'s own implementation's
critic on the current parameters).
"""
from __future__ import annotations

import math

import torch


def option_critic_losses(policy, batch: dict, gamma: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(policy loss: intra-option policy gradient plus termination gradient, critic loss, entropy)
    of a minibatch: ``batch`` holds state (B, S), goal (B, G), sample (B, A + 2) (the action, the
    option, whether it was chosen at this step), reward (B,), terminated (B,) bool (a fall: no
    bootstrap), next_state, next_goal (the observation after the step; a finished episode's
    final one). ``policy`` an ``OptionCriticPolicy``."""
    s, g, sample = batch["state"], batch["goal"], batch["sample"]
    action, option = sample[:, :-2], sample[:, -2].long()
    rows = torch.arange(len(option), device=option.device)
    means, stds, _ = policy.options(s)
    mean, std = means[rows, option], stds[rows, option]
    var = std ** 2
    log_pi = (-0.5 * ((action - mean) ** 2 / var + torch.log(2 * math.pi * var))).sum(-1)
    entropy = (0.5 * torch.log(2 * math.pi * math.e * var)).sum(-1).mean()
    q = policy.q(s, g)[rows, option]
    alive = (~batch["terminated"]).to(s.dtype)
    _, _, next_beta_all = policy.options(batch["next_state"])
    next_beta = next_beta_all[rows, option]
    with torch.no_grad():
        next_q_all = policy.q(batch["next_state"], batch["next_goal"])
        next_q, next_v = next_q_all[rows, option], next_q_all.max(dim=-1).values
        arrival = (1 - next_beta) * next_q + next_beta * next_v
        target = batch["reward"] + gamma * alive * arrival
        advantage = target - q
        termination_advantage = next_q - next_v + policy.termination_cost
    critic = 0.5 * ((q - target) ** 2).mean()
    intra_option = -(log_pi * advantage).mean()
    termination = (next_beta * termination_advantage * alive).mean()
    return intra_option + termination, critic, entropy
