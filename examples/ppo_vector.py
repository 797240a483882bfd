"""PPO in one file, on Gymnasium's vector API, for the QuadImpact environments.

    python examples/ppo_vector.py                        # 2 sync envs, 20480 env steps
    python examples/ppo_vector.py --num-envs 2 --vectorization-mode async --total-steps 100000
    python examples/ppo_vector.py --help                 # every option and its default

A plain, readable PPO: Gaussian policy with a state-independent log-std, separate actor and
critic MLPs, GAE, clipped surrogate, value loss and entropy bonus. The envs come from
``gymnasium.make_vec`` inside Gymnasium's vector wrappers (episode statistics, action
clipping, observation and reward normalisation). It prints one line per update and
``main()`` returns the figures, so a test can run it in-process.

Autoreset: Gymnasium 1.x vector envs default to ``AutoresetMode.NEXT_STEP``. The step that
ends an episode returns its final observation (bootstrapped from on truncation, not on
termination); the *next* call resets that sub-env, ignores its action and returns the reset
observation with reward 0. That call is no transition: it is masked out of GAE and of the
loss.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.wrappers import vector as vw
from torch import nn


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env-id", default="quadenv:QuadImpact-v0", help="Gymnasium ID")
    p.add_argument("--num-envs", type=int, default=2, help="sub-environments")
    p.add_argument("--vectorization-mode", choices=["sync", "async"], default="sync",
                   help="sync: one process; async: one worker process per env")
    p.add_argument("--max-episode-steps", type=int, default=None,
                   help="time limit per episode (default: the registration's, 800)")
    p.add_argument("--total-steps", type=int, default=20480,
                   help="env steps in all, rounded down to a multiple of num-envs * num-steps")
    p.add_argument("--num-steps", type=int, default=512, help="steps per env per rollout")
    p.add_argument("--seed", type=int, default=0, help="torch and env reset seed")
    # lr and epochs as agents/config.py's PPO_DEFAULTS: 3e-4 x 10 epochs gave approx. KL 0.02-0.03
    p.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate")
    p.add_argument("--gamma", type=float, default=0.99, help="discount")
    p.add_argument("--gae-lambda", type=float, default=0.95, help="GAE lambda")
    p.add_argument("--update-epochs", type=int, default=5, help="passes over each rollout")
    p.add_argument("--num-minibatches", type=int, default=8, help="minibatches per pass")
    p.add_argument("--clip", type=float, default=0.2, help="PPO ratio clip range")
    p.add_argument("--ent-coef", type=float, default=0.0, help="entropy bonus weight")
    p.add_argument("--vf-coef", type=float, default=0.5, help="value loss weight")
    p.add_argument("--max-grad-norm", type=float, default=0.5, help="gradient norm clip")
    p.add_argument("--init-log-std", type=float, default=-0.5, help="initial policy log-std")
    p.add_argument("--hidden", type=int, default=64, help="units per hidden layer")
    return p.parse_args(argv)


def linear(n_in: int, n_out: int, gain: float = float(np.sqrt(2))) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class Agent(nn.Module):
    """Actor (mean of a diagonal Gaussian, log-std a free parameter) and critic."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 64,
                 init_log_std: float = -0.5) -> None:
        super().__init__()
        self.critic = nn.Sequential(linear(obs_dim, hidden), nn.Tanh(),
                                    linear(hidden, hidden), nn.Tanh(), linear(hidden, 1, 1.0))
        self.actor = nn.Sequential(linear(obs_dim, hidden), nn.Tanh(),
                                   linear(hidden, hidden), nn.Tanh(), linear(hidden, act_dim, 0.01))
        self.log_std = nn.Parameter(torch.full((act_dim,), init_log_std))

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.actor(obs), self.log_std.exp())


def advantages(rew: torch.Tensor, val: torch.Tensor, term: torch.Tensor, done: torch.Tensor,
               valid: torch.Tensor, next_value: torch.Tensor, gamma: float,
               lam: float) -> torch.Tensor:
    """GAE over a (T, N) rollout. ``val[t]`` is V(obs[t]); ``next_value`` V of the obs after
    the last step. A step that ends an episode (``done``) does not look past itself; it
    bootstraps from the final observation (V at t + 1, the next call's obs) unless
    ``term``. Steps with ``valid`` 0 (NEXT_STEP autoreset calls) get advantage 0."""
    adv = torch.zeros_like(rew)
    last = torch.zeros_like(next_value)
    for t in reversed(range(len(rew))):
        v_next = next_value if t == len(rew) - 1 else val[t + 1]
        delta = rew[t] + gamma * v_next * (1 - term[t]) - val[t]
        last = (delta + gamma * lam * (1 - done[t]) * last) * valid[t]
        adv[t] = last
    return adv


def make_envs(args: argparse.Namespace) -> gym.vector.VectorEnv:
    kwargs = {} if args.max_episode_steps is None else {"max_episode_steps": args.max_episode_steps}
    envs = gym.make_vec(args.env_id, num_envs=args.num_envs,
                        vectorization_mode=args.vectorization_mode, **kwargs)
    envs = vw.RecordEpisodeStatistics(envs)  # innermost: records the raw rewards
    envs = vw.ClipAction(envs)  # the Gaussian sample is stored unclipped for its log-prob
    envs = vw.NormalizeObservation(envs)
    return vw.NormalizeReward(envs, gamma=args.gamma)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)  # small nets: the envs need the cores more than torch does
    N, T = args.num_envs, args.num_steps
    n_updates = max(1, args.total_steps // (N * T))
    envs = make_envs(args)
    obs_dim = envs.single_observation_space.shape[0]
    act_dim = envs.single_action_space.shape[0]
    agent = Agent(obs_dim, act_dim, args.hidden, args.init_log_std)
    start_params = nn.utils.parameters_to_vector(agent.parameters()).detach().clone()
    optim = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)

    obs_b = torch.zeros((T, N, obs_dim))
    act_b = torch.zeros((T, N, act_dim))
    logp_b, val_b, rew_b, term_b, done_b, valid_b = (torch.zeros((T, N)) for _ in range(6))
    episodes_per_env = np.zeros(N, dtype=int)
    returns: list[float] = []
    lengths: list[int] = []
    losses: dict[str, float] = {}
    obs, _ = envs.reset(seed=args.seed)  # sub-env i gets seed + i
    prev_done = np.zeros(N, dtype=bool)
    env_steps, t0 = 0, time.perf_counter()
    try:
        for update in range(1, n_updates + 1):
            n_returns = len(returns)
            for t in range(T):  # --- rollout
                obs_t = torch.as_tensor(obs, dtype=torch.float32)
                with torch.no_grad():
                    dist = agent.dist(obs_t)
                    action = dist.sample()
                    logp_b[t], val_b[t] = dist.log_prob(action).sum(-1), agent.value(obs_t)
                obs_b[t], act_b[t] = obs_t, action
                valid_b[t] = torch.as_tensor(~prev_done)  # False: an autoreset call
                obs, reward, term, trunc, info = envs.step(action.numpy())
                rew_b[t] = torch.as_tensor(reward, dtype=torch.float32)
                term_b[t] = torch.as_tensor(term, dtype=torch.float32)
                prev_done = np.logical_or(term, trunc)
                done_b[t] = torch.as_tensor(prev_done, dtype=torch.float32)
                for i in np.flatnonzero(info.get("_episode", [])):
                    episodes_per_env[i] += 1
                    returns.append(float(info["episode"]["r"][i]))
                    lengths.append(int(info["episode"]["l"][i]))
            env_steps += N * T

            with torch.no_grad():
                next_value = agent.value(torch.as_tensor(obs, dtype=torch.float32))
                adv_b = advantages(rew_b, val_b, term_b, done_b, valid_b, next_value,
                                   args.gamma, args.gae_lambda)
                ret_b = adv_b + val_b

            keep = valid_b.reshape(-1).bool()  # --- PPO on the real transitions only
            b_obs, b_act = obs_b.reshape(-1, obs_dim)[keep], act_b.reshape(-1, act_dim)[keep]
            b_logp, b_adv, b_ret = (x.reshape(-1)[keep] for x in (logp_b, adv_b, ret_b))
            b_adv = (b_adv - b_adv.mean()) / (b_adv.std() + 1e-8)
            n = len(b_obs)
            mb_size = -(-n // args.num_minibatches)  # ceil
            for _ in range(args.update_epochs):
                for mb in torch.randperm(n).split(mb_size):
                    dist = agent.dist(b_obs[mb])
                    log_ratio = dist.log_prob(b_act[mb]).sum(-1) - b_logp[mb]
                    ratio = log_ratio.exp()
                    adv = b_adv[mb]
                    pg_loss = torch.max(-adv * ratio,
                                        -adv * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
                    v_loss = 0.5 * (agent.value(b_obs[mb]) - b_ret[mb]).pow(2).mean()
                    entropy = dist.entropy().sum(-1).mean()
                    loss = pg_loss + args.vf_coef * v_loss - args.ent_coef * entropy
                    optim.zero_grad()
                    loss.backward()
                    nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                    optim.step()
            with torch.no_grad():
                approx_kl = ((ratio - 1) - log_ratio).mean()
            losses = {"policy": pg_loss.item(), "value": v_loss.item(),
                      "entropy": entropy.item(), "approx_kl": approx_kl.item()}

            sps = env_steps / (time.perf_counter() - t0)
            new = returns[n_returns:]
            ep = (f"{len(new)} episodes, return {np.mean(new):7.2f}, "
                  f"length {np.mean(lengths[n_returns:]):5.1f}" if new else "0 episodes")
            print(f"update {update}/{n_updates} | {env_steps} steps | {sps:4.0f} steps/s | {ep}"
                  f" | pi {losses['policy']:+.4f} v {losses['value']:.4f}"
                  f" ent {losses['entropy']:.2f} kl {losses['approx_kl']:.4f}", flush=True)
    finally:
        envs.close()
    end_params = nn.utils.parameters_to_vector(agent.parameters()).detach()
    return {"env_steps": env_steps, "updates": n_updates,
            "transitions": int(valid_b.sum().item()),  # of the last rollout
            "episodes": len(returns), "episodes_per_env": episodes_per_env.tolist(),
            "mean_return": float(np.mean(returns)) if returns else float("nan"),
            "mean_length": float(np.mean(lengths)) if lengths else float("nan"),
            "steps_per_second": env_steps / (time.perf_counter() - t0), "losses": losses,
            "param_change": float((end_params - start_params).norm()), "agent": agent}


if __name__ == "__main__":
    main()
