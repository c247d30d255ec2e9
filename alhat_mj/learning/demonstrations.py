"""Demonstrations: episodes of a baseline flown in the training env before training.

A frames-only baseline or a saved policy (``TrainConfig.demo_policy``; in the episodes drawn in
calm air ``demo_policy_calm`` where it is set; a policy is a ``PolicyTeacher``) flies
``demo_episodes`` episodes of the training env (seeds ``demo_seed`` ..., disjoint from the
validation and test seeds, ``alhat_mj.task.seeds``), seeing what the agent sees
(``view.AgentObservation``; a policy teacher its every env frame, through its own view).  Their
transitions go into an n-step buffer of their own, attached to the agent's replay buffer
(``replay.ShiftAugmentedReplayBuffer.attach_demonstrations``).  The agent still observes the
frames only: demonstrations are data, not an input.

Collected in a run folder (``parts``, ``train`` gives ``out/demonstrations/``), every
``PART_EPISODES`` episodes are saved as one part (``part_NNNN.npz``: the kept transitions, every
episode's outcome and teacher, the wall time); collecting again there loads the saved parts and
flies only the episodes after them.  Each episode is its own seed and every teacher starts each
episode afresh (the ``random`` baseline re-seeds per episode), so a collection stopped and
taken up again holds exactly the transitions of one that ran through.  Measured on the shipped
recipe (``windy_wide_edge_air.toml``, 25 episodes, one core): 28 s of flying, 1.6 s to save the
part (6.7 MB, compressed), 0.2 s to load it.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.buffers import NStepReplayBuffer

from ..atomic import atomic_write
from ..baselines import make_baseline
from .view import make_train_env

__all__ = ["collect_demonstrations", "add_demonstrations", "PolicyTeacher", "saved_parts",
           "parts_summary", "add_block", "fly_episode", "PART_EPISODES"]

#: episodes per saved part of a collection (about a minute of a wind recipe's teachers)
PART_EPISODES = 25
_FIELDS = ("obs", "next_obs", "actions", "rewards", "dones", "timeouts")


class PolicyTeacher:
    """A saved SAC policy (``policies.load_policy``) flying demonstrations in the training env:
    it is fed every env frame of each decision (``view.AgentObservation.frames``), as in its
    own evaluation, and decides with its own view.  It flies the training env's camera even
    where it was trained with another angle of view (``load_policy``'s ``any_camera``: a
    recipe's choice, such as windy_wide.toml's), and the run's decision period even where it
    was trained at another (``AgentView.set_decision_period``: windy_repeat1.toml's); a
    composite policy (gated, ensemble) must already decide at the run's period."""

    def __init__(self, name: str, config, field: str = "demo_policy"):
        from .policies import load_policy
        self.name = name
        self.agent = load_policy(name, config.env, any_camera=True)
        if self.agent.action_repeat != config.action_repeat:
            view = getattr(self.agent, "view", None)
            if view is None:
                raise ValueError(f"training parameter {field} {name!r} decides every "
                                 f"{self.agent.action_repeat} env steps, the run every "
                                 f"{config.action_repeat} (action_repeat), and a composite "
                                 f"policy's period cannot be changed")
            view.set_decision_period(config.action_repeat)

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


def saved_parts(parts: Path | None) -> list[Path]:
    """The saved parts of a collection in the folder ``parts``, in order (none if it is None
    or missing); what an interrupted write left there is removed."""
    if parts is None or not Path(parts).is_dir():
        return []
    for stale in Path(parts).glob(".*"):
        stale.unlink(missing_ok=True)
    files = sorted(Path(parts).glob("part_*.npz"))
    if [p.name for p in files] != [f"part_{i:04d}.npz" for i in range(len(files))]:
        raise ValueError(f"{parts}: the saved demonstration parts are not part_0000 ... "
                         f"part_{len(files) - 1:04d} ({[p.name for p in files]}); delete the "
                         f"folder to fly the demonstrations again")
    return files


def _block(episode_rows) -> dict:
    """The transitions (obs, next_obs, action, reward, done, timeout) as arrays by field."""
    columns = list(zip(*episode_rows)) if episode_rows else [[]] * len(_FIELDS)
    return {k: np.asarray(v) for k, v in zip(_FIELDS, columns)}


def _save_part(parts: Path, index: int, rows, outcomes, pilots, wall_s: float) -> None:
    """Part ``index`` of a collection: its kept transitions ``rows``, its episodes' outcomes
    and teachers, its wall time [s], written atomically into the folder ``parts``."""
    parts.mkdir(parents=True, exist_ok=True)
    block = _block(rows)

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, outcomes=np.asarray(outcomes, dtype=str),
                                pilots=np.asarray(pilots, dtype=str),
                                wall_s=np.float64(wall_s), **block)
    atomic_write(parts / f"part_{index:04d}.npz", write)


def parts_summary(parts: Path | None) -> tuple[int, float]:
    """(episodes, wall time [s]) of the saved parts in the folder ``parts``."""
    episodes, wall_s = 0, 0.0
    for path in saved_parts(parts):
        with np.load(path) as part:
            episodes += len(part["outcomes"])
            wall_s += float(part["wall_s"])
    return episodes, wall_s


def _load_parts(files: list[Path]):
    """(blocks, outcomes, pilots) of the saved parts ``files``."""
    blocks, outcomes, pilots = [], [], []
    for path in files:
        with np.load(path) as part:
            blocks.append({k: part[k] for k in _FIELDS})
            outcomes += [None if o == "None" else str(o) for o in part["outcomes"]]
            pilots += [str(p) for p in part["pilots"]]
    return blocks, outcomes, pilots


def collect_demonstrations(config, model, progress: bool = True, parts: Path | None = None,
                           extra=()):
    """Fly ``config.demo_episodes`` episodes of the training env (seeds ``config.demo_seed``,
    ...) with the baseline ``config.demo_policy``; returns (an n-step buffer holding exactly
    their transitions, the list of outcomes, the list of the baselines that flew them).
    Actions are stored scaled to the policy's [-1, 1] box, as SAC stores its own.  With
    ``config.demo_safe_only`` the buffer holds only the episodes that landed safely (the
    outcomes list still has every episode's).  With ``config.demo_policy_calm`` that baseline
    flies the episodes whose wind field is calm (``WindField.is_calm``, read from the env
    after its reset: which teacher flies is the only thing it decides).  ``parts``: the folder
    the collection is saved in part by part and taken up from (module docstring).  ``extra``:
    blocks of further transitions for the same buffer (``rescues.fly_rescues``)."""
    blocks, outcomes, pilots = _load_parts(saved_parts(parts))
    first = len(outcomes)
    if first > config.demo_episodes:
        raise ValueError(f"{parts} holds {first} demonstration episodes, more than demo_episodes "
                         f"{config.demo_episodes}")
    if first < config.demo_episodes:
        blocks += _fly(config, model, first, progress, parts, outcomes, pilots)
    blocks = [b for b in [*blocks, *extra] if len(b["rewards"])]
    if not blocks:
        raise ValueError(f"demo_safe_only: none of the {config.demo_episodes} demonstration "
                         f"episodes of {config.demo_policy} landed safely")
    buffer = NStepReplayBuffer(sum(len(b["rewards"]) for b in blocks), model.observation_space,
                               model.action_space, device=model.device, n_steps=config.n_steps,
                               gamma=config.gamma)
    while blocks:                   # block by block, each let go once it is in the buffer
        add_block(buffer, blocks.pop(0))
    return buffer, outcomes, pilots


def add_block(buffer, block: dict) -> None:
    """The transitions of ``block`` (``_FIELDS``) into ``buffer`` (one env), in order."""
    for o, no, a, r, d, timeout in zip(*(block[k] for k in _FIELDS)):
        buffer.add(o[None], no[None], a[None], np.array([r]), np.array([d]),
                   [{"TimeLimit.truncated": bool(timeout)}])


def fly_episode(env, obs, model, decide) -> tuple[list, dict]:
    """One episode of the training view ``env`` from its first observation ``obs``, each
    command [0, 1]^2 from ``decide(obs)`` (None: stop before the episode ends); returns (its
    transitions as ``_FIELDS`` rows, actions scaled to ``model``'s [-1, 1] box as SAC stores
    its own; the env's last info)."""
    episode, info, done = [], {}, False
    while not done:
        action = decide(obs)
        if action is None:
            break
        action = np.asarray(action, dtype=np.float32)
        next_obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        episode.append((obs, next_obs, model.policy.scale_action(action), reward, done,
                        truncated and not terminated))
        obs = next_obs
    return episode, info


def _fly(config, model, first: int, progress: bool, parts, outcomes: list, pilots: list):
    """Episodes ``first`` ... of the collection (``outcomes`` and ``pilots`` extended); their
    kept transitions as blocks, a part saved in ``parts`` every ``PART_EPISODES``."""
    teacher = _teacher("demo_policy", config)
    calm_teacher = _teacher("demo_policy_calm", config) if config.demo_policy_calm else teacher
    env = make_train_env(config)
    blocks, rows, t0 = [], [], time.time()
    episodes = range(first, config.demo_episodes)
    if progress:
        from tqdm import tqdm
        who = config.demo_policy + (f", {config.demo_policy_calm} in calm air"
                                    if config.demo_policy_calm else "")
        episodes = tqdm(episodes, desc=f"demonstrations ({who})", unit="episode",
                        initial=first, total=config.demo_episodes)
    for i in episodes:
        obs, _ = env.reset(seed=config.demo_seed + i)
        pilot = calm_teacher if env.unwrapped.task.wind.is_calm else teacher
        pilot.reset(env)
        episode, info = fly_episode(env, obs, model, lambda o, pilot=pilot: pilot.act(o, env))
        outcomes.append(info.get("outcome"))
        pilots.append(pilot.name)
        if not config.demo_safe_only or outcomes[-1] == "safe_landing":
            rows.extend(episode)
        if (i + 1) % PART_EPISODES == 0 or i + 1 == config.demo_episodes:
            start = (i // PART_EPISODES) * PART_EPISODES
            if parts is not None:
                _save_part(Path(parts), i // PART_EPISODES, rows, outcomes[start:],
                           pilots[start:], time.time() - t0)
            blocks.append(_block(rows))
            rows, t0 = [], time.time()
    env.close()
    return blocks


def add_demonstrations(config, model, progress: bool = True, parts: Path | None = None) -> dict:
    """Collect ``config``'s demonstrations (saved in and taken up from the folder ``parts``,
    ``collect_demonstrations``) and attach them to ``model``'s replay buffer with
    ``config.demo_fraction``; returns what they were (policy, episodes, transitions, safe rate,
    and with ``parts`` the episodes taken from it, ``taken_up``, where there were any)."""
    taken_up, earlier_s = parts_summary(parts)
    t0 = time.time()
    rescues = None
    if config.demo_rescues:
        from .rescues import fly_rescues, into_replay
        block, rescues = fly_rescues(config, model, parts, progress)
        if not config.demo_rescues_bc:
            into_replay(block, model)
        rescues = dict(rescues, into="demonstrations" if config.demo_rescues_bc
                       else "replay buffer")
    demos, outcomes, pilots = collect_demonstrations(
        config, model, progress, parts, extra=[block] if rescues and config.demo_rescues_bc
        else ())
    model.replay_buffer.attach_demonstrations(demos, config.demo_fraction)
    out = dict(policy=config.demo_policy, episodes=config.demo_episodes,
               kept=(sum(o == "safe_landing" for o in outcomes) if config.demo_safe_only
                     else len(outcomes)),
               transitions=int(demos.size()),
               safe_landing=sum(o == "safe_landing" for o in outcomes) / len(outcomes))
    out["wall_s"] = earlier_s + time.time() - t0      # not in the run's wall_s (the learning's)
    if taken_up:
        out["taken_up"] = taken_up
    if rescues:
        out["rescues"] = rescues            # flown again, their transitions in the buffer too
    if config.demo_policy_calm:      # per teacher: episodes flown and landed safely
        out["by_policy"] = {
            name: dict(episodes=pilots.count(name),
                       safe=sum(o == "safe_landing" for o, p in zip(outcomes, pilots) if p == name))
            for name in sorted(set(pilots))}
    return out
