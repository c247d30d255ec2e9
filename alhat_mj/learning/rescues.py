"""Rescue demonstrations: other policies' safe flights of episodes the shipped policy failed.

Every candidate's selection rule flies it and the shipped policy on the same fresh seeds
(``alhat rule``); of the episodes the shipped policy failed, each fine-tune of sessions 28-29
landed 60-85 %, and the shipped policy fails the same episode again when its start is moved by
a thousandth of a degree in 18 of 20 windy failures (``training/EXPERIMENTS.md``, session 30):
its failures are its decisions, and other policies' decisions land many of them.  A *rescue
file* keeps such flights as data: for each, its condition and seed, the policy that flew it (a
label and its files' fingerprint, ``resources.policy_files_digest``), its touchdown point, and
the brake command [0, 1]^2 of each of its decisions.  A seed gives the same hazards, wind and
gusts, so the same commands flown again give the same flight (checked: the touchdown point must
come out where it was recorded): in the training env's view (``view.make_train_env``) they
become demonstration transitions, added to the demonstrations' buffer beside the teachers'
(``TrainConfig.demo_rescues``).  The agent still sees frames only; the rescues are data.

Why: expert iteration (Anthony, Tian and Barber 2017, "Thinking fast and slow with deep
learning and tree search"): an improvement operator — here the best of several policies on
each episode — gives targets where the policy fails, and the policy is trained towards them.
Measured on the shipped recipe (``windy_rescue.toml``, session 30): it made the policy worse in
wind (1077 against 1100 of 1200 fresh episodes, p = 0.065); kept as a tool, not in a shipped
recipe.

The file (``.npz``): ``meta`` (JSON: ``task``, the task parameters every flight was flown with
but its condition, as ``TaskConfig.to_dict`` gives them; ``action_repeat``, the env steps each
command was held; ``failed_by``, the fingerprint of the
policy that failed them; ``sources``, free text on where they come from), and per flight
``conditions``, ``seeds``, ``pilots``, ``pilot_sha256``, ``decisions`` (its number of
decisions), ``touchdowns`` (x, y [m], world frame), ``starts`` (optional, default 0: the first
decision whose transition is kept; the earlier ones are flown only to reach it); ``commands``:
every flight's decisions in order, float32 (sum of decisions, 2).

A *takeover* rescue (``ensemble.TakeoverAgent``, ``training/record_takeovers.py``): the
failing policy flies the episode until a decision ``at`` and the rescuer from there, ``starts``
= ``at``; its kept transitions are a correction from states the failing policy itself reached.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..atomic import atomic_write
from ..task import seeds
from ..task.config import CONDITIONS

__all__ = ["record_flight", "write_rescues", "read_rescues", "fly_rescues", "into_replay",
           "FLOWN", "CONDITION_FIELDS"]

#: the file in a run's demonstrations folder holding its rescues' transitions once flown
FLOWN = "rescues_flown.npz"
_FLIGHT_FIELDS = ("conditions", "seeds", "pilots", "pilot_sha256", "decisions", "touchdowns")
#: the task parameters a condition sets (not kept in a rescue file's ``task``)
CONDITION_FIELDS = ("condition", *CONDITIONS["calm"])


class _Recorder:
    """A policy (``reset(env)``, ``act(obs, env)``) whose every env step's command is kept."""

    def __init__(self, agent):
        self.agent, self.name, self.commands = agent, getattr(agent, "name", "policy"), []

    def reset(self, env=None) -> None:
        self.agent.reset(env)
        self.commands = []

    def act(self, obs, env=None):
        action = np.asarray(self.agent.act(obs, env), dtype=np.float32)
        self.commands.append(action.copy())
        return action


def record_flight(agent, seed: int, env_kwargs: dict) -> tuple[np.ndarray, dict]:
    """Fly ``agent`` (a loaded policy deciding every ``agent.action_repeat`` env steps) on
    ``seed`` of the env ``gym.make(ENV_ID, **env_kwargs)``; returns (its decisions' commands,
    float32 (n, 2), the episode's record as ``evaluate``'s JSON gives it)."""
    from ..evaluation import evaluate
    recorder = _Recorder(agent)
    record = evaluate(recorder, episodes=1, seed=seed, env_kwargs=env_kwargs).records[0]
    steps = np.asarray(recorder.commands, dtype=np.float32)
    repeat = int(agent.action_repeat)
    decisions = steps[::repeat]
    held = np.repeat(decisions, repeat, axis=0)[:len(steps)]
    if not np.array_equal(held, steps):
        raise ValueError(f"the policy's command changed between its decisions (action_repeat "
                         f"{repeat}) on seed {seed}: it cannot be flown again per decision")
    return decisions, dict(record.__dict__)


def write_rescues(path, flights: list[dict], task: dict, action_repeat: int, failed_by: str,
                  sources: str) -> Path:
    """Write the rescue file ``path``: ``flights`` (dicts with condition, seed, pilot,
    pilot_sha256, commands (n, 2) and touchdown (x, y)), flown with the task parameters
    ``task`` but their condition, each command held ``action_repeat`` env steps."""
    if not flights:
        raise ValueError("write_rescues: no flights")
    meta = dict(task={k: v for k, v in task.items() if k not in CONDITION_FIELDS},
                action_repeat=int(action_repeat), failed_by=failed_by, sources=sources)
    arrays = dict(
        conditions=np.asarray([f["condition"] for f in flights], dtype=str),
        seeds=np.asarray([f["seed"] for f in flights], dtype=np.int64),
        pilots=np.asarray([f["pilot"] for f in flights], dtype=str),
        pilot_sha256=np.asarray([f["pilot_sha256"] for f in flights], dtype=str),
        decisions=np.asarray([len(f["commands"]) for f in flights], dtype=np.int64),
        touchdowns=np.asarray([f["touchdown"] for f in flights], dtype=np.float64),
        starts=np.asarray([f.get("start", 0) for f in flights], dtype=np.int64),
        commands=np.concatenate([np.asarray(f["commands"], dtype=np.float32)
                                 for f in flights]))
    read_rescues_arrays(arrays, path)                     # what is written can be read

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.asarray(json.dumps(meta, sort_keys=True)), **arrays)
    atomic_write(Path(path), write)
    return Path(path)


def read_rescues(path) -> tuple[dict, list[dict]]:
    """(meta, flights) of the rescue file ``path`` (module docstring), checked: a malformed
    file, a flight on a test or validation seed or of an unknown condition is a ValueError."""
    from ..resources import rescue_path
    given, path = path, rescue_path(path)
    if not path.is_file():
        raise ValueError(f"training parameter demo_rescues {str(given)!r}: no such file")
    try:
        with np.load(path) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: not a rescue file ({exc})") from None
    return meta, read_rescues_arrays(arrays, path)


def read_rescues_arrays(arrays: dict, path) -> list[dict]:
    """The flights of a rescue file's arrays, checked (``read_rescues``)."""
    missing = [k for k in _FLIGHT_FIELDS + ("commands",) if k not in arrays]
    if missing:
        raise ValueError(f"{path}: not a rescue file (no {', '.join(missing)})")
    n = len(arrays["seeds"])
    if any(len(arrays[k]) != n for k in _FLIGHT_FIELDS) or (
            int(arrays["decisions"].sum()) != len(arrays["commands"])):
        raise ValueError(f"{path}: its flights' fields and commands do not add up")
    commands = np.asarray(arrays["commands"], dtype=np.float32)
    if commands.ndim != 2 or commands.shape[1] != 2 or not (
            np.isfinite(commands).all() and (commands >= 0).all() and (commands <= 1).all()):
        raise ValueError(f"{path}: commands must be brake pairs in [0, 1]")
    ends = np.cumsum(arrays["decisions"])
    starts = np.asarray(arrays.get("starts", np.zeros(n, dtype=np.int64)))
    if len(starts) != n or not np.issubdtype(starts.dtype, np.integer) or not (
            (starts >= 0) & (starts < arrays["decisions"])).all():
        raise ValueError(f"{path}: starts must give each flight a decision of its own "
                         f"(0 <= start < decisions)")
    flights = []
    for i in range(n):
        seed, condition = int(arrays["seeds"][i]), str(arrays["conditions"][i])
        if condition not in CONDITIONS:
            raise ValueError(f"{path}: flight {i} has condition {condition!r}, not one of "
                             f"{sorted(CONDITIONS)}")
        for kept_out in (seeds.TEST, seeds.VALIDATION):
            if kept_out.overlaps(seed, 1):
                raise ValueError(f"{path}: flight {i} is on seed {seed}, one of the {kept_out}")
        flights.append(dict(condition=condition, seed=seed, pilot=str(arrays["pilots"][i]),
                            pilot_sha256=str(arrays["pilot_sha256"][i]),
                            touchdown=tuple(float(v) for v in arrays["touchdowns"][i]),
                            start=int(starts[i]),
                            commands=commands[ends[i] - arrays["decisions"][i]:ends[i]]))
    return flights


def _flight_env(config, condition: str, task: dict):
    """The training env of ``config`` in ``condition`` with no calm mixture, checked to be the
    env the rescues were flown in (``task``: their parameters but the condition's)."""
    from .view import make_train_env
    env = make_train_env(config, condition=condition, calm_fraction=0.0)
    flown = env.unwrapped.task.config.to_dict()
    wrong = {k: (flown.get(k), v) for k, v in task.items()
             if json.loads(json.dumps(flown.get(k))) != json.loads(json.dumps(v))}
    if wrong:
        env.close()
        raise ValueError(f"training parameter demo_rescues: the rescues were flown with task "
                         f"parameters the training env does not have (name: (training env, "
                         f"rescues)) {wrong}")
    return env


def fly_rescues(config, model, folder: Path | None, progress: bool = True):
    """Fly the rescue file ``config.demo_rescues`` again in the training env's view; returns
    (a block of the transitions, each flight's from its start on, of the flights that landed
    where they were recorded, as ``demonstrations`` keeps its parts' blocks; a summary dict).
    With ``folder`` the block is kept there (``FLOWN``) and taken from it on a resumed run."""
    from .demonstrations import _FIELDS, _block
    kept = None if folder is None else Path(folder) / FLOWN
    meta, flights = read_rescues(config.demo_rescues)
    if meta.get("action_repeat") != config.action_repeat:
        raise ValueError(f"training parameter demo_rescues {config.demo_rescues!r}: its "
                         f"commands are held {meta.get('action_repeat')} env steps each, the "
                         f"run's action_repeat is {config.action_repeat}")
    if kept is not None and kept.is_file():
        with np.load(kept) as part:
            return {k: part[k] for k in _FIELDS}, json.loads(str(part["summary"]))
    rows, summary = [], dict(file=str(config.demo_rescues), flights=len(flights), kept=0,
                             not_reproduced=[], transitions=0)
    items = flights
    if progress:
        from tqdm import tqdm
        items = tqdm(flights, desc="rescue flights", unit="episode")
    envs: dict = {}
    try:
        for flight in items:
            if flight["condition"] not in envs:
                envs[flight["condition"]] = _flight_env(config, flight["condition"],
                                                        meta.get("task", {}))
            episode, info = _replay(envs[flight["condition"]], flight, model)
            td = info.get("touchdown_position")
            if (info.get("outcome") == "safe_landing" and td is not None
                    and np.allclose(td, flight["touchdown"], rtol=0.0, atol=1e-6)):
                rows.extend(episode[flight["start"]:])    # those before only lead there
                summary["kept"] += 1
            else:
                summary["not_reproduced"].append([flight["condition"], flight["seed"]])
    finally:
        for env in envs.values():
            env.close()
    block = _block(rows)
    summary["transitions"] = len(rows)
    if kept is not None:
        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez_compressed(f, summary=np.asarray(json.dumps(summary)), **block)
        kept.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(kept, write)
    return block, summary


def _replay(env, flight: dict, model):
    """One rescue flown again: (its transitions, the env's last info)."""
    from .demonstrations import fly_episode
    obs, _ = env.reset(seed=flight["seed"])
    commands = iter(flight["commands"])
    return fly_episode(env, obs, model, lambda _: next(commands, None))


def into_replay(block: dict, model) -> None:
    """The rescue transitions ``block`` into ``model``'s own replay buffer (one env), before its
    first step: sampled as its own transitions, reinforcement-learning data only
    (``TrainConfig.demo_rescues_bc`` false)."""
    from .demonstrations import add_block
    buffer, n = model.replay_buffer, len(block["rewards"])
    if buffer.size() + n > buffer.buffer_size:
        raise ValueError(f"training parameter buffer_size {buffer.buffer_size}: the "
                         f"{n} rescue transitions do not fit beside the {buffer.size()} held")
    add_block(buffer, block)
