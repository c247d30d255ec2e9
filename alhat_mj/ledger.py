"""A policy's fresh-seed flights, pooled across rules and sessions: ``alhat pool``.

Every selection rule (``alhat_mj.rules``) flies the policy to beat on seeds nothing was flown
on before, so those flights, pooled over every rule, measure it on more episodes than any test
table.  A rule's folder keeps whole evaluation JSONs (about 0.4 KB an episode) and lives on the
machine that flew it; a *ledger* keeps what pooling needs, small enough to commit
(``training/ledger/shipped.json``), so that a pooled figure is a command anyone can rerun::

    {"policy": "shipped", "sha256": "<policy_fingerprint at the flights>",
     "codes": {"s": "safe_landing", "h": "hazard_landing", ...},
     "blocks": [{"condition": "windy", "seed": 42840, "episodes": 800,
                 "task": {"edge_visible": true}, "rule": "training/rules/windy_rl.toml",
                 "outcomes": "sshs..."}, ...]}

``outcomes`` has one letter (``codes``) per episode, seeds ``seed`` ... ``seed + episodes - 1``
in order.  Pooling refuses what would miscount: flights of other policy files (another
fingerprint), two blocks of one condition whose seeds overlap without being the same block
(the same block flown by two rules is counted once; if its outcomes differ that is an error),
and blocks of different tasks.
"""

from __future__ import annotations

import json
from pathlib import Path

from .atomic import atomic_write_text
from .evaluation import EvaluationResult, wilson_interval
from .task.config import OUTCOMES

__all__ = ["CODES", "blocks_from_rule_folder", "load_ledger", "merge", "pool", "pool_text",
           "write_ledger", "read_sources", "window_rates", "window_dispersion"]

#: one letter per outcome (``task.config.OUTCOMES``)
CODES = {"s": "safe_landing", "h": "hazard_landing", "f": "flipped", "o": "out_of_bounds",
         "t": "time_limit"}
_LETTER = {outcome: code for code, outcome in CODES.items()}
_BLOCK_KEYS = {"condition", "seed", "episodes", "task", "rule", "outcomes"}


def blocks_from_rule_folder(folder: str | Path, policy: str = "shipped") -> tuple[list, str]:
    """The blocks ``policy`` flew in the rule folder ``folder`` (``alhat rule --out``; its
    ``flights.json`` says who flew what) and the policy fingerprint they were flown with."""
    folder = Path(folder)
    manifest_file = folder / "flights.json"
    if not manifest_file.is_file():
        raise ValueError(f"pool: {folder} is not a rule folder (no flights.json) nor a ledger")
    rule = None                  # the verdict's, else the one the folder was flown for
    for name in ("verdict.json", "rule.json"):
        if rule is None and (folder / name).is_file():
            rule = json.loads((folder / name).read_text()).get("rule")
    if rule and Path(rule).is_absolute() and Path(rule).is_relative_to(Path.cwd()):
        rule = str(Path(rule).relative_to(Path.cwd()))      # as the repository names it
    blocks, prints = [], set()
    for name, what in sorted(json.loads(manifest_file.read_text()).items()):
        if what.get("policy") != policy:
            continue
        if "sha256" not in what:
            raise ValueError(f"pool: {folder / name} was flown before policy fingerprints were "
                             f"recorded; its policy files cannot be checked")
        result = EvaluationResult.from_dict(json.loads((folder / name).read_text()))
        seeds = [r.seed for r in result.records]
        if seeds != list(range(what["seed"], what["seed"] + what["episodes"])):
            raise ValueError(f"pool: {folder / name} does not hold episodes {what['seed']}-"
                             f"{what['seed'] + what['episodes'] - 1} in order")
        task = {k: v for k, v in what["task"].items() if k != "condition"}
        blocks.append(dict(condition=what["task"]["condition"], seed=what["seed"],
                           episodes=what["episodes"], task=task, rule=rule or str(folder),
                           outcomes="".join(_LETTER[r.outcome] for r in result.records)))
        prints.add(what["sha256"])
    if not blocks:
        raise ValueError(f"pool: {folder} holds no flights of policy {policy!r}")
    if len(prints) > 1:
        raise ValueError(f"pool: {folder} holds flights of {policy!r} with different policy "
                         f"files (fingerprints {sorted(prints)})")
    return blocks, prints.pop()


def load_ledger(path: str | Path) -> dict:
    """The ledger in ``path`` (module docstring), every block checked."""
    try:
        ledger = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"pool: ledger {path} unreadable ({exc})") from None
    if not isinstance(ledger, dict) or {"policy", "sha256", "blocks"} - set(ledger):
        raise ValueError(f"pool: ledger {path} needs policy, sha256 and blocks")
    if ledger.get("codes", CODES) != CODES:
        raise ValueError(f"pool: ledger {path} codes {ledger['codes']!r} are not {CODES!r}")
    for i, block in enumerate(ledger["blocks"]):
        where = f"pool: ledger {path} blocks[{i}]"
        if not isinstance(block, dict) or set(block) != _BLOCK_KEYS:
            raise ValueError(f"{where} must have the keys {sorted(_BLOCK_KEYS)}")
        if len(block["outcomes"]) != block["episodes"] or set(block["outcomes"]) - set(CODES):
            raise ValueError(f"{where}: outcomes must be {block['episodes']} letters of "
                             f"{''.join(CODES)}, got {block['outcomes'][:40]!r}...")
    return ledger


def merge(policy: str, parts: list[tuple[list, str]]) -> dict:
    """One ledger of ``policy`` from ``(blocks, fingerprint)`` parts (module docstring: what
    is refused); blocks sorted by condition and seed."""
    prints = list({fingerprint for _, fingerprint in parts})
    if len(prints) != 1:
        raise ValueError(f"pool: the flights of {policy!r} were flown with different policy "
                         f"files (fingerprints {sorted(map(str, prints))}); pool one version "
                         f"at a time")
    kept: dict[tuple, dict] = {}
    for blocks, _ in parts:
        for block in blocks:
            key = (block["condition"], block["seed"], block["episodes"])
            same = kept.get(key)
            if same is None:
                kept[key] = block
            elif same["outcomes"] != block["outcomes"] or same["task"] != block["task"]:
                raise ValueError(f"pool: {block['condition']} {block['seed']}-"
                                 f"{block['seed'] + block['episodes'] - 1} flown twice "
                                 f"({same['rule']}, {block['rule']}) with different "
                                 f"{'outcomes' if same['task'] == block['task'] else 'tasks'}")
    blocks = [kept[key] for key in sorted(kept)]
    for a, b in zip(blocks, blocks[1:]):
        if a["condition"] == b["condition"] and b["seed"] < a["seed"] + a["episodes"]:
            raise ValueError(f"pool: {a['condition']} seeds {a['seed']}-"
                             f"{a['seed'] + a['episodes'] - 1} ({a['rule']}) and {b['seed']}-"
                             f"{b['seed'] + b['episodes'] - 1} ({b['rule']}) overlap: the same "
                             f"episodes would count twice")
    tasks = sorted({json.dumps(b["task"], sort_keys=True) for b in blocks})
    if len(tasks) > 1:
        raise ValueError(f"pool: the blocks were flown with different tasks {tasks}; pool one "
                         f"task at a time")
    return dict(policy=policy, sha256=prints[0], codes=CODES, blocks=blocks)


def read_sources(paths: list[str | Path], policy: str = "shipped") -> dict:
    """One ledger of ``policy`` from rule folders and ledger files (``alhat pool PATH...``)."""
    if not paths:
        raise ValueError("pool: give at least one rule folder or ledger file")
    parts = []
    for path in map(Path, paths):
        if path.is_dir():
            parts.append(blocks_from_rule_folder(path, policy))
            continue
        ledger = load_ledger(path)
        if ledger["policy"] != policy:
            raise ValueError(f"pool: ledger {path} is of policy {ledger['policy']!r}, not "
                             f"{policy!r} (--policy)")
        parts.append((ledger["blocks"], ledger["sha256"]))
    return merge(policy, parts)


def write_ledger(ledger: dict, path: str | Path) -> Path:
    """``ledger`` as JSON in ``path`` (atomically: a reader never sees half a file)."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"pool --write {path}: is a folder, not a ledger file")
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_text(path, json.dumps(ledger, indent=1) + "\n")


def pool(ledger: dict) -> dict[str, dict]:
    """Per condition: blocks, episodes, the count of every outcome, and the safe-landing rate
    with its 95 % Wilson interval."""
    out: dict[str, dict] = {}
    for block in ledger["blocks"]:
        row = out.setdefault(block["condition"], dict(blocks=0, episodes=0,
                                                      **{o: 0 for o in OUTCOMES}))
        row["blocks"] += 1
        row["episodes"] += block["episodes"]
        for code in block["outcomes"]:
            row[CODES[code]] += 1
    for row in out.values():
        row["safe_rate"] = row["safe_landing"] / row["episodes"]
        row["safe_ci95"] = wilson_interval(row["safe_landing"], row["episodes"])
    return out


def pool_text(ledger: dict, now: str | None = None) -> str:
    """The pooled figures as a Markdown table; ``now`` the policy's fingerprint today (said
    when it is not the ledger's).  A baseline has no files (fingerprint None)."""
    task = ledger["blocks"][0]["task"] if ledger["blocks"] else {}
    files = ("none (a baseline)" if ledger["sha256"] is None else ledger["sha256"][:12]
             + ("" if now in (None, ledger["sha256"]) else
                f" (NOT the files there now: {now[:12]})"))
    lines = [f"{ledger['policy']} on fresh seeds: {len(ledger['blocks'])} blocks, task "
             f"{json.dumps(task, sort_keys=True)}, policy files {files}", "",
             "| condition | blocks | episodes | safe | safe rate [95 % Wilson] | hazard | "
             "out of bounds | flipped | time limit |", "|---|---|---|---|---|---|---|---|---|"]
    for condition, row in sorted(pool(ledger).items()):
        low, high = row["safe_ci95"]
        lines.append(f"| {condition} | {row['blocks']} | {row['episodes']} | "
                     f"{row['safe_landing']} | {100 * row['safe_rate']:.1f} % "
                     f"[{100 * low:.1f}, {100 * high:.1f}] | {row['hazard_landing']} | "
                     f"{row['out_of_bounds']} | {row['flipped']} | {row['time_limit']} |")
    return "\n".join(lines)


def window_rates(ledger: dict, condition: str, window: int) -> list[float]:
    """The safe-landing rates of consecutive ``window``-episode windows of ``condition``'s
    episodes (its blocks in seed order, windows running across block boundaries; a last,
    shorter window left out): how far a table of ``window`` episodes moves by its draw alone.
    A ``ValueError`` names ``window`` where it is not a positive integer or where the condition
    has fewer episodes than one window."""
    from .checks import integer_parameter

    window = integer_parameter("window", window, 1)
    letters = "".join(b["outcomes"] for b in sorted(ledger["blocks"], key=lambda b: b["seed"])
                      if b["condition"] == condition)
    if len(letters) < window:
        raise ValueError(f"pool: window {window} is more than the {len(letters)} episodes of "
                         f"condition {condition!r}")
    return [letters[i:i + window].count("s") / window
            for i in range(0, len(letters) - window + 1, window)]


def window_dispersion(rates: list[float], rate: float, window: int) -> tuple[float, float]:
    """Whether ``window``-episode windows (``window_rates``) spread more than a binomial at the
    pooled ``rate`` would: (the windows' sample variance over the binomial's, the chi-square
    homogeneity p-value of sum (k - n p)^2 / (n p (1 - p)) on len(rates) - 1 degrees of
    freedom).  A ratio near 1 and a large p say the blocks differ by chance alone; (nan, nan)
    for fewer than two windows or a rate of 0 or 1."""
    import numpy as np
    from scipy.stats import chi2

    counts = window * np.asarray(rates, dtype=float)
    spread = window * rate * (1.0 - rate)
    if counts.size < 2 or spread <= 0.0:
        return float("nan"), float("nan")
    statistic = float(((counts - window * rate) ** 2).sum()) / spread
    return float(counts.var(ddof=1)) / spread, float(chi2.sf(statistic, counts.size - 1))
