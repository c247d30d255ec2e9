"""Demonstrations: episodes of a baseline flown in the training env before training.

A frames-only baseline or a saved policy (``TrainConfig.demo_policy``; in the episodes drawn in
calm air ``demo_policy_calm`` where it is set; a policy is a ``PolicyTeacher``) flies
``demo_episodes`` episodes of the training env (seeds ``demo_seed`` ..., disjoint from the
validation and test seeds, ``alhat_mj.task.seeds``), seeing what the agent sees
(``view.AgentObservation``; a policy teacher its every env frame, through its own view).  Their
transitions go into an n-step buffer of their own, attached to the agent's replay buffer
(``replay.ShiftAugmentedReplayBuffer.attach_demonstrations``).  The agent still observes the
frames only: demonstrations are data, not an input.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.buffers import NStepReplayBuffer

from ..baselines import make_baseline
from .view import make_train_env

__all__ = ["collect_demonstrations", "add_demonstrations", "PolicyTeacher"]


class PolicyTeacher:
    """A saved SAC policy (``policies.load_policy``) flying demonstrations in the training env:
    it is fed every env frame of each decision (``view.AgentObservation.frames``), as in its
    own evaluation, and decides with its own view; its action repeat must be the env's.  It
    flies the training env's camera even where it was trained with another angle of view
    (``load_policy``'s ``any_camera``: a recipe's choice, such as windy_wide.toml's)."""

    def __init__(self, name: str, config, field: str = "demo_policy"):
        from .policies import load_policy
        self.name = name
        self.agent = load_policy(name, config.env, any_camera=True)
        if self.agent.action_repeat != config.action_repeat:
            raise ValueError(f"training parameter {field} {name!r} decides every "
                             f"{self.agent.action_repeat} env steps, the run every "
                             f"{config.action_repeat} (action_repeat)")

    def reset(self, env, repeat=None) -> None:
        self.agent.reset(env.unwrapped)

    def act(self, obs, env) -> np.ndarray:
        for frames in env.frames:          # the held step(s), then the decision
            action = self.agent.act(frames)
        return action


def _teacher(field: str, config):
    """The teacher the ``config`` field ``field`` names: a baseline, or a saved policy
    ("shipped" or a folder) as a ``PolicyTeacher``."""
    from ..baselines import BASELINES
    name = getattr(config, field)
    if name in BASELINES:
        return make_baseline(name, seed=config.demo_seed)
    return PolicyTeacher(name, config, field)


def collect_demonstrations(config, model, progress: bool = True):
    """Fly ``config.demo_episodes`` episodes of the training env (seeds ``config.demo_seed``,
    ...) with the baseline ``config.demo_policy``; returns (an n-step buffer holding exactly
    their transitions, the list of outcomes, the list of the baselines that flew them).
    Actions are stored scaled to the policy's [-1, 1] box, as SAC stores its own.  With
    ``config.demo_safe_only`` the buffer holds only the episodes that landed safely (the
    outcomes list still has every episode's).  With ``config.demo_policy_calm`` that baseline
    flies the episodes whose wind field is calm (``WindField.is_calm``, read from the env
    after its reset: which teacher flies is the only thing it decides)."""
    teacher = _teacher("demo_policy", config)
    calm_teacher = _teacher("demo_policy_calm", config) if config.demo_policy_calm else teacher
    env = make_train_env(config)
    rows, outcomes, pilots = [], [], []
    episodes = range(config.demo_episodes)
    if progress:
        from tqdm import tqdm
        who = config.demo_policy + (f", {config.demo_policy_calm} in calm air"
                                    if config.demo_policy_calm else "")
        episodes = tqdm(episodes, desc=f"demonstrations ({who})", unit="episode")
    for i in episodes:
        obs, _ = env.reset(seed=config.demo_seed + i)
        pilot = calm_teacher if env.unwrapped.task.wind.is_calm else teacher
        pilot.reset(env)
        done, episode = False, []
        while not done:
            action = np.asarray(pilot.act(obs, env), dtype=np.float32)
            next_obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            episode.append((obs, next_obs, model.policy.scale_action(action), reward, done,
                            truncated and not terminated))
            obs = next_obs
        outcomes.append(info.get("outcome"))
        pilots.append(pilot.name)
        if not config.demo_safe_only or outcomes[-1] == "safe_landing":
            rows.extend(episode)
    env.close()
    if not rows:
        raise ValueError(f"demo_safe_only: none of the {config.demo_episodes} demonstration "
                         f"episodes of {config.demo_policy} landed safely")
    buffer = NStepReplayBuffer(len(rows), model.observation_space, model.action_space,
                               device=model.device, n_steps=config.n_steps, gamma=config.gamma)
    for o, no, a, r, d, timeout in rows:
        buffer.add(o[None], no[None], a[None], np.array([r]), np.array([d]),
                   [{"TimeLimit.truncated": timeout}])
    return buffer, outcomes, pilots


def add_demonstrations(config, model, progress: bool = True) -> dict:
    """Collect ``config``'s demonstrations and attach them to ``model``'s replay buffer with
    ``config.demo_fraction``; returns what they were (policy, episodes, transitions, safe rate)."""
    demos, outcomes, pilots = collect_demonstrations(config, model, progress)
    model.replay_buffer.attach_demonstrations(demos, config.demo_fraction)
    out = dict(policy=config.demo_policy, episodes=config.demo_episodes,
               kept=(sum(o == "safe_landing" for o in outcomes) if config.demo_safe_only
                     else len(outcomes)),
               transitions=int(demos.size()),
               safe_landing=sum(o == "safe_landing" for o in outcomes) / len(outcomes))
    if config.demo_policy_calm:      # per teacher: episodes flown and landed safely
        out["by_policy"] = {
            name: dict(episodes=pilots.count(name),
                       safe=sum(o == "safe_landing" for o, p in zip(outcomes, pilots) if p == name))
            for name in sorted(set(pilots))}
    return out
