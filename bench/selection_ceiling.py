"""Evidence for issue 5: what choosing among the answers we already have could reach against ip.

Issue 5 asks ``hdb_track`` to be below ip at 5, 10 and 15 % observed on at least 8 of the 10 pairs,
in both protocols. This reads committed results (``docs/{paper,closed_loop}_recorded/results.json``)
and takes, per pair and condition, the lowest mean MSE of every method that is not an IP (``hdb``,
``hdb_track``, their ``_no_human`` ablations, ``mean``), chosen after the fact, as if an oracle knew
which answer wins on each pair. No rule that picks or blends between these answers per pair can
count more pairs below ip than this; a count short of 8 here says a better predictor is needed, not
a better choice. Writes ``bench/results/selection_ceiling.json``.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import numpy as np
from output import RESULTS, write_json

DOCS = Path(__file__).parent.parent / "docs"


def ceiling(results: dict, conditions: tuple[float, ...]) -> list[dict[str, object]]:
    """Per condition: pairs where the best non-IP method is below ip, and per pair that method and its margin."""
    runs = collections.defaultdict(list)
    for run in results["runs"]:
        runs[(run["method"], run["pair"], run["condition"])].append(run["mse"])
    mse = {key: float(np.mean(values)) for key, values in runs.items()}
    candidates = [m for m in results["methods"] if not m.startswith("ip")]
    rows = []
    for condition in conditions:
        pairs = []
        for pair in results["pairs"]:
            best = min(candidates, key=lambda m: mse[(m, pair, condition)])
            margin = mse[("ip", pair, condition)] - mse[(best, pair, condition)]
            pairs.append(
                {
                    "pair": pair,
                    "best": best,
                    "margin": margin,
                    "hdb_track_margin": mse[("ip", pair, condition)] - mse[("hdb_track", pair, condition)],
                }
            )
        rows.append({"condition": condition, "below_ip": sum(p["margin"] > 0 for p in pairs), "pairs": pairs})
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--conditions", nargs="+", type=float, default=[5, 10, 15])
    parser.add_argument("--out", type=Path, default=RESULTS / "selection_ceiling.json")
    args = parser.parse_args(argv)
    document = {"candidates": "every method not an IP, chosen per pair after the fact", "protocols": {}}
    for protocol in ("paper", "closed_loop"):
        source = DOCS / f"{protocol}_recorded" / "results.json"
        rows = ceiling(json.loads(source.read_text()), tuple(args.conditions))
        document["protocols"][protocol] = {"source": str(source.relative_to(DOCS.parent)), "conditions": rows}
        for row in rows:
            thin = [f"{p['pair']} {p['best']} {p['margin']:+.2f}" for p in row["pairs"] if abs(p["margin"]) < 0.3]
            tracked = sum(p["hdb_track_margin"] > 0 for p in row["pairs"])
            print(
                f"{protocol} {row['condition']:g} %: best of ours below ip on {row['below_ip']} of "
                f"{len(row['pairs'])} pairs (hdb_track {tracked}); within 0.3: {', '.join(thin)}"
            )
    write_json(args.out, document)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
