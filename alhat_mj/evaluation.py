"""Evaluation of a policy (``alhat_mj.baselines.Policy``) over seeded episodes.

``evaluate`` runs episode i with ``env.reset(seed=seed + i)`` — so two policies evaluated with
the same ``seed`` and ``episodes`` meet the same hazard fields and initial states — and keeps
one ``EpisodeRecord`` per episode.  ``EvaluationResult.summary()`` gives the outcome rates
(``alhat_mj.task.OUTCOMES``), the safe-landing rate's 95% Wilson score interval, and the
means of return [-], length [control steps] and touchdown clearance [m] (signed distance of
the touchdown point to the nearest hazard boundary, ``HazardField.clearance``).
``format_table`` prints results side by side as Markdown.
"""

from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text
from .checks import integer_parameter
from .task import ENV_ID, OUTCOMES

__all__ = ["wilson_interval", "mcnemar_exact", "paired_comparison", "pooled_comparison",
           "paired_by_wind", "comparison_text", "SampledPolicy",
           "EpisodeRecord", "EvaluationResult", "evaluate", "evaluate_side_by_side",
           "format_table"]


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927), from
    ``scipy.stats.binomtest(successes, n).proportion_ci(confidence, method="wilson")``:

        centre = (p + z^2 / 2n) / (1 + z^2 / n),
        half   = z / (1 + z^2 / n) * sqrt(p (1 - p) / n + z^2 / 4n^2),   p = successes / n,

    z the two-sided normal quantile of ``confidence`` (1.959964 for 95 %); (low, high) in
    [0, 1], exactly 0 at 0 successes and 1 at n.
    """
    from scipy.stats import binomtest

    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n <= 0:
        raise ValueError(f"wilson_interval: n must be a positive integer, got {n!r}")
    if (isinstance(successes, bool) or not isinstance(successes, numbers.Integral)
            or not 0 <= successes <= n):
        raise ValueError(f"wilson_interval: successes must be an integer in [0, n={n}], "
                         f"got {successes!r}")
    if (isinstance(confidence, bool) or not isinstance(confidence, numbers.Real)
            or not 0 < confidence < 1):
        raise ValueError(f"wilson_interval: confidence must be in (0, 1), got {confidence!r}")
    ci = binomtest(int(successes), int(n)).proportion_ci(float(confidence), method="wilson")
    low = 0.0 if successes == 0 else max(0.0, float(ci.low))
    high = 1.0 if successes == n else min(1.0, float(ci.high))
    return low, high


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar test (McNemar 1947; the exact binomial form): the p-value of
    ``b`` and ``c`` discordant pairs (episodes only the first, only the second policy landed
    safely) under "either is equally likely", i.e. the two-sided exact binomial test of b
    successes in b + c trials at 1/2 (``scipy.stats.binomtest``; 2 P(X <= min(b, c)) capped at
    1); 1 when there is no discordant pair."""
    from scipy.stats import binomtest

    for name, v in (("b", b), ("c", c)):
        integer_parameter(f"mcnemar_exact: {name}", v, 0)
    if b + c == 0:
        return 1.0
    return float(binomtest(int(b), int(b + c), 0.5).pvalue)


def paired_comparison(first, second) -> dict:
    """Safe landings of two ``EvaluationResult`` on the seeds both flew: counts, the
    discordant pairs, the episodes at least one of them landed (``either_safe``, the union) and
    neither landed (``neither_safe``), the difference [percentage points] and the exact McNemar
    p-value."""
    a = {r.seed: r.outcome == "safe_landing" for r in first.records}
    b = {r.seed: r.outcome == "safe_landing" for r in second.records}
    shared = sorted(set(a) & set(b))
    if not shared:
        raise ValueError(f"paired_comparison: {first.policy} and {second.policy} share no seed")
    only_first = sum(a[s] and not b[s] for s in shared)
    only_second = sum(b[s] and not a[s] for s in shared)
    return dict(first=first.policy, second=second.policy, episodes=len(shared),
                first_safe=sum(a[s] for s in shared), second_safe=sum(b[s] for s in shared),
                only_first_safe=only_first, only_second_safe=only_second,
                either_safe=sum(a[s] or b[s] for s in shared),
                neither_safe=sum(not (a[s] or b[s]) for s in shared),
                difference_pp=100.0 * (only_first - only_second) / len(shared),
                mcnemar_p=mcnemar_exact(only_first, only_second))


def paired_by_wind(first, second, edges) -> list[dict]:
    """``paired_comparison`` of two ``EvaluationResult`` within each mean-wind bin [e_k,
    e_k+1) of ``edges`` [m/s] (the last bin closed), the bin read from ``first``'s record of
    each seed (the same draw as ``second``'s: a seed's wind does not depend on the policy);
    each dict gains ``wind_bin`` (low, high).  Empty bins are left out.  ``edges``: at least
    two finite speeds >= 0, increasing, else a ValueError naming it; records without a wind
    speed (evaluations older than the wind) are a ValueError too."""
    from dataclasses import replace

    edges = [float(e) for e in edges]
    if len(edges) < 2 or not all(math.isfinite(e) and e >= 0 for e in edges) \
            or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError(f"wind bin edges must be at least two finite speeds >= 0 [m/s], "
                         f"increasing, got {edges}")
    speed = {r.seed: r.wind_speed for r in first.records}
    if any(v is None for v in speed.values()):
        raise ValueError(f"paired_by_wind: {first.policy}'s records carry no wind speed")
    rows = []
    for k, (low, high) in enumerate(zip(edges, edges[1:])):
        last = k == len(edges) - 2
        seeds = {s for s, v in speed.items() if low <= v < high or (last and v == high)}
        pick = [replace(res, records=[r for r in res.records if r.seed in seeds])
                for res in (first, second)]
        if not pick[1].records:          # no seed of the bin flown by both
            continue
        rows.append({**paired_comparison(*pick), "wind_bin": (low, high)})
    return rows


def pooled_comparison(comparisons: list[dict]) -> dict:
    """``paired_comparison`` dicts of several pairs (e.g. one per condition, each on its own
    episodes) summed into one: the counts and discordant pairs added, the difference and the
    exact McNemar p-value from the sums (the pooled test the selection rules use)."""
    if not comparisons:
        raise ValueError("pooled_comparison: no comparison to pool")
    keys = ("episodes", "first_safe", "second_safe", "only_first_safe", "only_second_safe",
            "either_safe", "neither_safe")
    r = {k: sum(c[k] for c in comparisons) for k in keys}
    r.update(first=comparisons[0]["first"], second=comparisons[0]["second"],
             difference_pp=100.0 * (r["only_first_safe"] - r["only_second_safe"]) / r["episodes"],
             mcnemar_p=mcnemar_exact(r["only_first_safe"], r["only_second_safe"]))
    return r


def comparison_text(r: dict, head: str | None = None) -> str:
    """Two lines for a ``paired_comparison`` (or ``pooled_comparison``) dict, as ``alhat
    compare`` prints them; ``head`` replaces the opening "N shared episodes"."""
    head = head or f"{r['episodes']} shared episodes"
    return (f"{head}: {r['first']} {r['first_safe']} safe, "
            f"{r['second']} {r['second_safe']} safe; only {r['first']}: {r['only_first_safe']}, "
            f"only {r['second']}: {r['only_second_safe']}; difference "
            f"{r['difference_pp']:+.1f} points, exact McNemar p = {r['mcnemar_p']:.3g}\n"
            f"either lands {r['either_safe']} ({100.0 * r['either_safe'] / r['episodes']:.1f} %), "
            f"neither {r['neither_safe']}")


class SampledPolicy:
    """``agent`` (a policy: ``name``, ``reset(env)``, ``act(obs, env)``) that also keeps
    ``sample(env)`` of the unwrapped env before every action: ``tracks`` holds one list per
    episode (each ``reset`` starts the next), for diagnostics that read the simulator's truth
    along the flights an ``evaluate`` runs."""

    def __init__(self, agent, sample):
        self.agent, self.sample = agent, sample
        self.name = getattr(agent, "name", type(agent).__name__)
        self.tracks: list[list] = []

    def reset(self, env=None) -> None:
        self.agent.reset(env)
        self.tracks.append([])

    def act(self, obs, env=None):
        self.tracks[-1].append(self.sample(env))
        return self.agent.act(obs, env)


@dataclass(frozen=True)
class EpisodeRecord:
    """One episode: ``seed`` passed to ``env.reset``; ``outcome`` (one of ``OUTCOMES``);
    ``touchdown_position`` payload (x, y) at touchdown [m] or None; ``touchdown_clearance``
    [m] (< 0 inside a hazard) or None; ``episode_return`` sum of rewards; ``length`` control
    steps; ``clipped_actions`` steps whose action was out of [0, 1]."""

    seed: int
    outcome: str
    touchdown_position: tuple[float, float] | None
    touchdown_clearance: float | None
    episode_return: float
    length: int
    clipped_actions: int
    #: the episode's mean wind at the reference height [m/s] and its direction [deg]
    wind_speed: float | None = None
    wind_direction: float | None = None
    #: what the policy reports of the episode (its ``episode_info()``, e.g. a gated policy's
    #: switch, ``learning.gated``); None for policies that report nothing
    policy_info: dict | None = None


@dataclass
class EvaluationResult:
    """The records of one ``evaluate`` call."""

    policy: str
    seed: int
    episodes: int
    records: list[EpisodeRecord] = field(default_factory=list)
    #: the task parameters the episodes were flown with (``TaskConfig.to_dict``)
    task: dict | None = None

    def rate(self, outcome: str) -> float:
        """Fraction of the episodes that ended in ``outcome``."""
        if outcome not in OUTCOMES:
            raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
        if not self.records:
            return math.nan
        return sum(r.outcome == outcome for r in self.records) / len(self.records)

    def summary(self) -> dict:
        """Rates of every outcome, the safe-landing Wilson 95% interval and the means."""
        n = len(self.records)
        safe = sum(r.outcome == "safe_landing" for r in self.records)
        low, high = wilson_interval(safe, n) if n else (math.nan, math.nan)
        clear = [r.touchdown_clearance for r in self.records if r.touchdown_clearance is not None]
        out = dict(policy=self.policy, seed=self.seed, episodes=n,
                   safe_landing=self.rate("safe_landing") if n else math.nan,
                   safe_landing_ci95=(low, high))
        for outcome in OUTCOMES[1:]:
            out[outcome] = self.rate(outcome) if n else math.nan
        returns = [r.episode_return for r in self.records]
        out["mean_return"] = float(np.mean(returns)) if n else math.nan
        out["mean_length"] = float(np.mean([r.length for r in self.records])) if n else math.nan
        out["mean_clearance"] = float(np.mean(clear)) if clear else math.nan
        return out

    @classmethod
    def from_dict(cls, entry: dict) -> EvaluationResult:
        """The result ``to_dict`` wrote (summary figures are recomputed from the records)."""
        records = []
        for r in entry["records"]:
            r = dict(r)
            if r.get("touchdown_position") is not None:
                r["touchdown_position"] = tuple(r["touchdown_position"])
            records.append(EpisodeRecord(**r))
        return cls(policy=entry["policy"], seed=entry["seed"], episodes=entry["episodes"],
                   records=records, task=entry.get("task"))

    def to_dict(self) -> dict:
        """``summary()``, the task parameters and ``records``, all plain JSON types (NaN/inf
        become None)."""
        return _jsonable(dict(self.summary(), task=self.task,
                              records=[asdict(r) for r in self.records]))

    def save_json(self, path) -> Path:
        """Write ``to_dict()`` to ``path`` (parents created) through a temporary file renamed
        over it, so a reader never sees half a file; returns the path."""
        return atomic_write_text(check_writable(path),
                                 json.dumps(self.to_dict(), indent=2, allow_nan=False))


def check_writable(path) -> Path:
    """``path`` as a Path whose folder exists (created) and is writable, and which is not a
    folder itself; else a ValueError naming it — checked before the episodes are run."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--json {path}: is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--json {path}: cannot create its folder ({exc.strerror})") from None
    if not os.access(path.parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"--json {path}: not writable")
    return path


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _check_int(name: str, value, minimum: int) -> int:
    return integer_parameter(f"evaluate: {name}", value, minimum)


def evaluate(policy, episodes: int = 20, seed: int = 0, env=None, env_kwargs: dict | None = None,
             progress: bool = False) -> EvaluationResult:
    """Run ``policy`` for ``episodes`` episodes, episode i from ``env.reset(seed=seed + i)``.

    ``env``: a Gymnasium env of ``ENV_ID`` (left open), or None to make one with
    ``gym.make(ENV_ID, **env_kwargs)`` (closed at the end).  The policy's ``reset`` and ``act``
    get the unwrapped env.  ``progress`` shows a tqdm bar with the running safe-landing rate.
    """
    episodes = _check_int("episodes", episodes, 1)
    seed = _check_int("seed", seed, 0)
    if env is not None and env_kwargs:
        raise ValueError("evaluate: pass either env or env_kwargs, not both")
    own = env is None
    if own:
        import gymnasium as gym

        import alhat_mj  # noqa: F401  (registers ENV_ID)
        env = gym.make(ENV_ID, **(env_kwargs or {}))
    base = env.unwrapped
    result = EvaluationResult(policy=getattr(policy, "name", type(policy).__name__), seed=seed,
                              episodes=episodes, task=base.task.config.to_dict())
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=episodes, desc=result.policy, unit="ep")
    try:
        for i in range(episodes):
            obs, info = env.reset(seed=seed + i)
            policy.reset(base)
            total, steps = 0.0, 0
            while True:
                action = np.asarray(policy.act(obs, base), dtype=np.float32)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
                if terminated or truncated:
                    break
            report = getattr(policy, "episode_info", None)
            result.records.append(_record(seed + i, info, total, steps,
                                          None if report is None else report()))
            if bar is not None:
                bar.update(1)
                bar.set_postfix(safe=f"{result.rate('safe_landing'):.2f}")
    finally:
        if bar is not None:
            bar.close()
        if own:
            env.close()
    return result


def evaluate_side_by_side(policies: dict, episodes: int, seed: int, env_kwargs: dict | None,
                          json_prefix: str | None = None, label=None, head=None) -> dict:
    """Fly each of ``policies`` (key -> policy) on the same episodes (``evaluate`` with a
    progress bar), print its safe landings after ``label(key, result)`` (default: its policy
    name), write it to ``{json_prefix}{key}.json`` where ``json_prefix`` is given, then print
    every later one against the first (``comparison_text``, headed ``head(first, key)`` where
    given); returns key -> ``EvaluationResult``.  The diagnostics' variant comparisons."""
    results = {}
    for key, policy in policies.items():
        results[key] = r = evaluate(policy, episodes, seed, env_kwargs=env_kwargs, progress=True)
        name = r.policy if label is None else label(key, r)
        print(f"{name}: {sum(x.outcome == 'safe_landing' for x in r.records)} of {episodes} safe")
        if json_prefix:
            r.save_json(f"{json_prefix}{key}.json")
    first, *others = results
    for key in others:
        print(comparison_text(paired_comparison(results[first], results[key]),
                              None if head is None else head(first, key)))
    return results


def _record(seed: int, info: dict, total: float, steps: int, policy_info) -> EpisodeRecord:
    """The ``EpisodeRecord`` of an episode that ended with the env's ``info``."""
    td = info.get("touchdown_position")
    cl = info.get("touchdown_clearance")
    return EpisodeRecord(
        seed=seed, outcome=str(info.get("outcome") or "time_limit"),
        touchdown_position=None if td is None else (float(td[0]), float(td[1])),
        touchdown_clearance=None if cl is None else float(cl),
        episode_return=total, length=steps, clipped_actions=int(info.get("clipped_actions", 0)),
        wind_speed=info.get("wind_speed"), wind_direction=info.get("wind_direction"),
        policy_info=policy_info)


def _pct(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{100.0 * x:.1f}"


def _num(x: float, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def format_table(results) -> str:
    """Markdown table, one row per ``EvaluationResult``."""
    header = ("| policy | episodes | safe landing % [95% CI] | hazard % | flipped % | "
              "out of bounds % | mean return | mean length | mean clearance [m] |")
    lines = [header, "|" + "---|" * 9]
    for res in results:
        s = res.summary()
        low, high = s["safe_landing_ci95"]
        lines.append(
            f"| {s['policy']} | {s['episodes']} | {_pct(s['safe_landing'])} "
            f"[{_pct(low)}, {_pct(high)}] | {_pct(s['hazard_landing'])} | {_pct(s['flipped'])} | "
            f"{_pct(s['out_of_bounds'])} | {_num(s['mean_return'])} | {_num(s['mean_length'])} | "
            f"{_num(s['mean_clearance'], 2)} |")
    return "\n".join(lines)
