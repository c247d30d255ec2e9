"""Selection rules written before looking: ``alhat rule RULE.toml --candidate P``.

The project ships a new policy only by a rule fixed before its candidate is flown, on seeds
nothing was chosen on, with a paired test on shared seeds (training/EXPERIMENTS.md).  A rule
file states it once, so that it can be committed before the run and applied by a command
instead of by hand::

    # training/rules/NAME.toml
    against = "shipped"            # the policy to beat (a name or folder, as --policy takes)
    alpha = 0.05                   # exact McNemar p below which the wind gain counts
    calm_slack = 4                 # calm landings at least the other's less this many
    task = { edge_visible = true } # task parameters of every flight
    wind = [{ condition = "windy", seed = 33500, episodes = 400 },
            { condition = "breezy", seed = 33900, episodes = 200 }]
    calm = [{ condition = "calm", seed = 34100, episodes = 200 }]

The candidate passes if and only if (a) it lands more of the ``wind`` episodes (all blocks
pooled) than ``against`` with exact McNemar p < ``alpha`` and (b) at least ``against``'s
``calm`` landings less ``calm_slack`` (every block pooled).  Each flight is an ``alhat
evaluate`` run (camera backend unless ``task`` says otherwise) kept as
``OUT/{candidate,against}_{condition}_{seed}.json`` and reused when the command is run again
with the same policy argument and task (``OUT/flights.json`` records who flew what), so an
interrupted rule loses at most the flight it was in; ``OUT/verdict.json`` holds the figures
and the verdict, ``OUT/rule.json`` the rule file's path (written before the first flight, so
that a folder flown ``--against-only`` names its rule too: ``alhat pool``).  The manifest also
records each saved policy's fingerprint (``policy_fingerprint``: the SHA-256 of the files in its
folder), so a policy retrained or replaced under the same path is flown again, not taken from
the old flight.
"""

from __future__ import annotations

import json
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .atomic import atomic_write_text
from .checks import integer_parameter
from .evaluation import EvaluationResult, comparison_text, paired_comparison, pooled_comparison

__all__ = ["Rule", "Block", "load_rule", "verdict", "apply_rule", "fly_against",
           "policy_fingerprint"]

_KEYS = {"against", "alpha", "calm_slack", "task", "wind", "calm"}


@dataclass(frozen=True)
class Block:
    """Episodes ``seed`` ... ``seed + episodes - 1`` of ``condition``."""

    condition: str
    seed: int
    episodes: int

    def name(self) -> str:
        return f"{self.condition}_{self.seed}"


@dataclass(frozen=True)
class Rule:
    """A selection rule (module docstring); ``source`` names its file in error messages."""

    wind: tuple[Block, ...]
    calm: tuple[Block, ...]
    against: str = "shipped"
    alpha: float = 0.05
    calm_slack: int = 4
    task: dict = field(default_factory=dict)
    source: str = "rule"


def _block(entry, where: str) -> Block:
    if not isinstance(entry, dict) or set(entry) != {"condition", "seed", "episodes"}:
        raise ValueError(f"{where} must be a table with condition, seed and episodes, got "
                         f"{entry!r}")
    for key, least in (("seed", 0), ("episodes", 1)):
        integer_parameter(f"{where} {key}", entry[key], least)
    from .task.config import CONDITIONS
    if entry["condition"] not in CONDITIONS:
        raise ValueError(f"{where} condition must be one of {sorted(CONDITIONS)}, got "
                         f"{entry['condition']!r}")
    return Block(entry["condition"], entry["seed"], entry["episodes"])


def load_rule(path: str | Path) -> Rule:
    """The rule in the TOML file ``path``, every field validated by name."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"rule {path}: unreadable ({exc})") from None
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ValueError(f"rule {path}: unknown field(s) {unknown}; known: {sorted(_KEYS)}")
    blocks = {}
    for part in ("wind", "calm"):
        entries = data.get(part)
        if not isinstance(entries, list) or not entries:
            raise ValueError(f"rule {path}: {part} must be a non-empty list of blocks, got "
                             f"{entries!r}")
        blocks[part] = tuple(_block(e, f"rule {path}: {part}[{i}]") for i, e in enumerate(entries))
    every = [b for part in blocks.values() for b in part]
    if len({b.name() for b in every}) < len(every):
        raise ValueError(f"rule {path}: two blocks fly the same condition and seed")
    alpha = data.get("alpha", 0.05)
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not 0 < alpha < 1:
        raise ValueError(f"rule {path}: alpha must be in (0, 1), got {alpha!r}")
    slack = data.get("calm_slack", 4)
    integer_parameter(f"rule {path}: calm_slack", slack, 0)
    against, task = data.get("against", "shipped"), data.get("task", {})
    if not isinstance(against, str) or not against:
        raise ValueError(f"rule {path}: against must be a policy name or folder, got {against!r}")
    if not isinstance(task, dict):
        raise ValueError(f"rule {path}: task must be a table of task parameters, got {task!r}")
    from .task.config import TaskConfig
    for b in every:                                # the task parameters checked by name now
        TaskConfig.from_kwargs(**dict(task, condition=b.condition))
    return Rule(blocks["wind"], blocks["calm"], against, float(alpha), slack, dict(task),
                str(path))


def verdict(wind: list[dict], calm: list[dict], alpha: float, calm_slack: int) -> dict:
    """The rule's decision from ``paired_comparison`` dicts (candidate first) of its wind and
    calm blocks: the pooled figures, (a), (b) and ``passes``."""
    w, c = pooled_comparison(wind), pooled_comparison(calm)
    gain = w["first_safe"] > w["second_safe"] and w["mcnemar_p"] < alpha
    calm_ok = c["first_safe"] >= c["second_safe"] - calm_slack
    return dict(wind=w, calm=c, wind_gain=bool(gain), calm_kept=bool(calm_ok),
                passes=bool(gain and calm_ok), alpha=alpha, calm_slack=calm_slack)


def policy_fingerprint(policy: str) -> str | None:
    """SHA-256 over the files that hold ``policy`` (as ``alhat evaluate --policy`` takes it;
    ``resources.policy_files_digest``: a file's bytes; a shipped policy's folder: its
    policy.safetensors and metadata.json; another folder: its .zip and .json files but a run's
    state).  None for a baseline's name or a path that does not exist (its flight reports
    that).  A composite policy's members in other folders are not part of it."""
    from .baselines import BASELINES
    from .resources import policy_files_digest, policy_path
    if policy in BASELINES:
        return None
    return policy_files_digest(policy_path(policy))


def _kept(path: Path, entry, what: dict) -> bool:
    """Whether the flight in ``path``, recorded as ``entry`` in the manifest, is ``what``: the
    same policy argument, episodes, task and fingerprint (an entry written before fingerprints
    were recorded matches on the rest, with a notice)."""
    if not path.is_file() or not isinstance(entry, dict):
        return False
    if "sha256" not in entry:
        if {k: v for k, v in what.items() if k != "sha256"} != entry:
            return False
        if what["sha256"] is not None:
            print(f"{path.name}: flown before policy fingerprints were recorded; taken as "
                  f"{what['policy']} without checking its files", file=sys.stderr)
        return True
    return entry == what


def _flight(policy: str, block: Block, rule: Rule, out: Path, role: str, workers: int,
            progress: bool) -> EvaluationResult:
    """The evaluation of ``policy`` on ``block``: from ``out`` if its manifest
    (``flights.json``) says this policy (the same files) flew these episodes with this task
    there, else flown and recorded.  The manifest is read again after the flight, before its
    entry is added: a flight can take an hour, and another run on the same folder (the
    ``--against-only`` side still flying while the candidate's starts) may have recorded its
    own in the meantime."""
    from .parallel import evaluate_named
    path, manifest_file = out / f"{role}_{block.name()}.json", out / "flights.json"
    env = dict(rule.task, condition=block.condition)
    what = json.loads(json.dumps(dict(policy=policy, seed=block.seed, episodes=block.episodes,
                                      task=env, sha256=policy_fingerprint(policy))))
    if _kept(path, _manifest(manifest_file).get(path.name), what):
        return EvaluationResult.from_dict(json.loads(path.read_text()))
    result = evaluate_named(None if policy == "shipped" else policy, block.episodes, block.seed,
                            env, workers=workers, progress=progress)
    result.save_json(path)
    manifest = _manifest(manifest_file)
    manifest[path.name] = what
    atomic_write_text(manifest_file, json.dumps(manifest, indent=1))
    return result


def _manifest(manifest_file: Path) -> dict:
    """The flights recorded in ``manifest_file`` (``flights.json``), {} before the first."""
    return json.loads(manifest_file.read_text()) if manifest_file.is_file() else {}


def _rule_folder(rule: Rule, out: str | Path) -> Path:
    """``out``, made if missing, with ``rule.json`` naming ``rule``'s file."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "rule.json", json.dumps({"rule": rule.source}, indent=1))
    return out


def fly_against(rule: Rule, out: str | Path, workers: int = 1, progress: bool = True) -> None:
    """Only ``rule.against``'s flights (kept in ``out`` for ``apply_rule``): the side that does
    not wait for the candidate, flown while it trains."""
    out = _rule_folder(rule, out)
    for block in (*rule.wind, *rule.calm):
        _flight(rule.against, block, rule, out, "against", workers, progress)


def apply_rule(rule: Rule, candidate: str, out: str | Path, workers: int = 1,
               progress: bool = True, report=print) -> dict:
    """Fly ``candidate`` and ``rule.against`` on every block (reusing ``out``'s flights), and
    decide; the verdict (``verdict``, with each block's comparison) is written to
    ``out/verdict.json`` and its lines go to ``report``."""
    out = _rule_folder(rule, out)
    pairs = {}
    for part in ("wind", "calm"):
        pairs[part] = []
        for block in getattr(rule, part):
            first = _flight(candidate, block, rule, out, "candidate", workers, progress)
            second = _flight(rule.against, block, rule, out, "against", workers, progress)
            r = paired_comparison(first, second)
            r["first"], r["second"] = candidate, rule.against
            report(comparison_text(r, f"{block.condition} {block.seed}-"
                                      f"{block.seed + block.episodes - 1}"))
            pairs[part].append(dict(r, block=block.name()))
    v = verdict(pairs["wind"], pairs["calm"], rule.alpha, rule.calm_slack)
    w, c = v["wind"], v["calm"]
    report(f"(a) wind pooled: {w['first_safe']} against {w['second_safe']} of {w['episodes']}, "
           f"exact McNemar p = {w['mcnemar_p']:.3g} -> "
           f"{'met' if v['wind_gain'] else 'not met'} (more, p < {rule.alpha:g})")
    report(f"(b) calm: {c['first_safe']} against {c['second_safe']} of {c['episodes']} -> "
           f"{'met' if v['calm_kept'] else 'not met'} (at least {rule.against}'s less "
           f"{rule.calm_slack})")
    report(f"verdict: {candidate} {'PASSES' if v['passes'] else 'does not pass'} the rule "
           f"{rule.source}")
    record = dict(v, rule=rule.source, candidate=candidate, against=rule.against,
                  blocks={k: pairs[k] for k in pairs})
    atomic_write_text(out / "verdict.json", json.dumps(record, indent=1))
    return record
