"""``alhat compare``: paired comparison of ``alhat evaluate --json`` files on their shared seeds
(exact McNemar test, ``evaluation.paired_comparison``), pairs pooled, and with ``--wind-bins``
each pair within bins of the episodes' mean wind (``evaluation.paired_by_wind``)."""

from __future__ import annotations

import json
from pathlib import Path


def add_compare_command(sub) -> None:
    cp = sub.add_parser("compare", help="paired comparison of two evaluations on their shared "
                        "seeds (exact McNemar test); more pairs are also pooled")
    cp.add_argument("files", nargs="+", metavar="A B", help="`alhat evaluate --json` files in "
                    "pairs on the same seeds, one policy first in every pair (A B [A2 B2 ...], "
                    "e.g. a pair per condition)")
    cp.add_argument("--wind-bins", nargs="+", type=float, metavar="V", default=None,
                    help="also compare each pair within bins of the episodes' mean wind at the "
                    "reference height, with these edges [m/s], e.g. 0 1 3 5 (the last bin "
                    "closed; the wind is read from the first file of the pair)")
    cp.set_defaults(func=cmd_compare)


def cmd_compare(args) -> int:
    from . import evaluation as ev
    if len(args.files) % 2:
        raise ValueError(f"compare: files come in pairs (A B [A2 B2 ...]), got {len(args.files)}")
    results, pairs = [], []
    for path in args.files:
        try:
            results.append(ev.EvaluationResult.from_dict(json.loads(Path(path).read_text())))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path} is not an `alhat evaluate --json` file ({exc})") from None
    for k in range(0, len(results), 2):
        pairs.append(r := ev.paired_comparison(results[k], results[k + 1]))
        if r["first"] == r["second"]:        # two runs of one policy name: name them by file
            r["first"], r["second"] = Path(args.files[k]).stem, Path(args.files[k + 1]).stem
        print(ev.comparison_text(r))
        for b in ev.paired_by_wind(results[k], results[k + 1], args.wind_bins) \
                if args.wind_bins is not None else ():
            b.update(first=r["first"], second=r["second"])
            head = f"  mean wind {b['wind_bin'][0]:g}-{b['wind_bin'][1]:g} m/s, " \
                   f"{b['episodes']} episodes"
            print(ev.comparison_text(b, head).replace("\n", "\n  "))
    if len(pairs) > 1:
        r = ev.pooled_comparison(pairs)
        print(ev.comparison_text(r, f"pooled over {len(pairs)} pairs, {r['episodes']} episodes"))
    return 0
