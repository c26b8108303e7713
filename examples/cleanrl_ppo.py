"""A CleanRL-style PPO loop on ``primo/Imitation-v0``, read top to bottom.

It shows that a CleanRL user trains on primo's environment as on any Gymnasium vector env:
``gymnasium.make_vec``, Dict observations flattened into one vector, SAME_STEP autoreset. It is
the plain baseline (one Gaussian MLP policy), not MCP: that is ``primo pretrain``.

    python examples/cleanrl_ppo.py --num-envs 32 --iterations 50 --clips data_fixtures/humanoid/*.json
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium
import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import imitation  # noqa: E402,F401  (registers primo/Imitation-v0)


def flatten(obs: dict) -> torch.Tensor:
    return torch.from_numpy(np.concatenate([obs["state"], obs["goal"]], axis=1))


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--clips", nargs="+", default=sorted(str(c) for c in Path("data_fixtures/humanoid").glob("*.json")),
                   help="reference clips (default: the bundled humanoid corpus)")
    p.add_argument("--num-envs", type=int, default=16, help="parallel simulations")
    p.add_argument("--steps", type=int, default=64, help="control steps per iteration and environment")
    p.add_argument("--iterations", type=int, default=10, help="PPO iterations")
    p.add_argument("--seed", type=int, default=0, help="seed of the environment and the networks")
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)
    envs = gymnasium.make_vec("primo/Imitation-v0", num_envs=args.num_envs, character="humanoid", clips=args.clips,
                              seed=args.seed)
    obs_dim = envs.single_observation_space["state"].shape[0] + envs.single_observation_space["goal"].shape[0]
    act_dim = envs.single_action_space.shape[0]
    actor = nn.Sequential(nn.Linear(obs_dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, act_dim))
    critic = nn.Sequential(nn.Linear(obs_dim, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1))
    log_std = nn.Parameter(torch.full((act_dim,), -1.0))
    optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters(), log_std], lr=3e-4)
    gamma, lam, clip = 0.95, 0.95, 0.2

    obs, _ = envs.reset(seed=args.seed)
    obs = flatten(obs)
    history = []
    for iteration in range(args.iterations):
        batch_obs, batch_act, batch_logp, batch_rew, batch_done, batch_val = [], [], [], [], [], []
        for _ in range(args.steps):
            with torch.no_grad():
                dist = torch.distributions.Normal(actor(obs), log_std.exp())
                action = dist.sample()
                value = critic(obs).squeeze(-1)
            next_obs, reward, terminated, truncated, _ = envs.step(action.clamp(-1, 1).numpy())
            batch_obs.append(obs)
            batch_act.append(action)
            batch_logp.append(dist.log_prob(action).sum(-1))
            batch_val.append(value)
            batch_rew.append(torch.as_tensor(reward, dtype=torch.float32))
            batch_done.append(torch.as_tensor(terminated | truncated, dtype=torch.float32))
            obs = flatten(next_obs)
        with torch.no_grad():
            next_value = critic(obs).squeeze(-1)
        # GAE(lambda); a finished episode's bootstrap is cut (truncations treated as ends for brevity).
        advantages = torch.zeros(args.steps, args.num_envs)
        gae = torch.zeros(args.num_envs)
        for t in reversed(range(args.steps)):
            nv = next_value if t == args.steps - 1 else batch_val[t + 1]
            delta = batch_rew[t] + gamma * nv * (1 - batch_done[t]) - batch_val[t]
            gae = delta + gamma * lam * (1 - batch_done[t]) * gae
            advantages[t] = gae
        returns = advantages + torch.stack(batch_val)
        b_obs, b_act = torch.cat(batch_obs), torch.cat(batch_act)
        b_logp, b_adv, b_ret = torch.cat(batch_logp), advantages.reshape(-1), returns.reshape(-1)
        b_adv = (b_adv - b_adv.mean()) / (b_adv.std() + 1e-8)
        for _ in range(4):
            for idx in torch.randperm(len(b_obs)).split(256):
                dist = torch.distributions.Normal(actor(b_obs[idx]), log_std.exp())
                ratio = (dist.log_prob(b_act[idx]).sum(-1) - b_logp[idx]).exp()
                policy_loss = -torch.min(ratio * b_adv[idx], ratio.clamp(1 - clip, 1 + clip) * b_adv[idx]).mean()
                value_loss = 0.5 * (critic(b_obs[idx]).squeeze(-1) - b_ret[idx]).pow(2).mean()
                optimizer.zero_grad()
                (policy_loss + value_loss).backward()
                optimizer.step()
        mean_reward = float(torch.stack(batch_rew).mean())
        history.append(mean_reward)
        print(f"iteration {iteration + 1}/{args.iterations}: mean reward per step {mean_reward:.3f}")
    envs.close()
    return {"mean_reward_per_step": history}


if __name__ == "__main__":
    main()
