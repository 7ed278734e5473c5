"""The model card's robustness table: `siwnet robustness --json` of two models on several seeds, side by side.

    python demo_model/robustness_table.py --old work/robust/bench/s*-siwnet-demo.json \
        --new work/robust/bench/s*-siwnet-demo-robust.json

Per kind and severity: the p99 |friction change| and the coverage of the rows still `ok`
(mean over the seeds, and their range), and the frames refused, for each model; the goals
of benchmarks/README.md (benign changes p99 <= 0.02; degradations covered within 0.03 of
clean, or refused) checked per seed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

BENIGN_LIMIT = 0.02
COVERAGE_MARGIN = 0.03
DEGRADATIONS = {("fog", 0.6), ("low-light", 0.3), ("blur", 3.0)}


def load(paths: list[str]) -> list[dict]:
    return [json.loads(Path(p).read_text()) for p in sorted(paths)]


def spread(values: list[float | None], digits: int = 3) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "-"
    mean = sum(known) / len(known)
    return f"{mean:.{digits}f} ({min(known):.{digits}f}-{max(known):.{digits}f})"


def rows(results: list[dict]) -> dict[tuple[str, float], list[dict]]:
    table: dict[tuple[str, float], list[dict]] = {("clean", 0.0): [r["clean"] for r in results]}
    for result in results:
        for row in result["rows"]:
            table.setdefault((row["kind"], row["severity"]), []).append(row)
    return table


def goal(key: tuple[str, float], row: dict, clean: dict) -> bool | None:
    if row.get("benign"):
        return row["change_p99"] is not None and row["change_p99"] <= BENIGN_LIMIT
    if key in DEGRADATIONS:
        return row["frames"] == 0 or row["coverage"] >= clean["coverage"] - COVERAGE_MARGIN
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", nargs="+", required=True, help="JSON of the old model, one per seed")
    parser.add_argument("--new", nargs="+", required=True, help="JSON of the new model, the same seeds")
    args = parser.parse_args()
    old, new = load(args.old), load(args.new)
    old_rows, new_rows = rows(old), rows(new)
    frames = sum(r["frames"] for r in new)
    print(
        f"{len(new)} seeds ({', '.join(str(r['seed']) for r in new)}), {frames} frames in all; mean over the "
        "seeds (range); goal: benign p99 <= 0.02, degradations covered within 0.03 of clean or refused, per seed\n"
    )
    print("| change | old p99 change | new p99 change | old coverage | new coverage | new refused | goal old / new |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for key, old_list in old_rows.items():
        new_list = new_rows.get(key, [])
        name = "clean" if key[0] == "clean" else f"{key[0]} {key[1]:g}" + (" (benign)" if old_list[0]["benign"] else "")
        verdicts = []
        for model_rows, results in ((old_list, old), (new_list, new)):
            met = [goal(key, row, result["clean"]) for row, result in zip(model_rows, results)]
            verdicts.append("-" if None in met or not met else f"{sum(met)}/{len(met)}")
        refused = sum(row["refused"] for row in new_list)
        total = sum(row["refused"] + row["frames"] for row in new_list)
        print(
            f"| {name} | {spread([r['change_p99'] for r in old_list])} | {spread([r['change_p99'] for r in new_list])} "
            f"| {spread([r['coverage'] for r in old_list], 2)} | {spread([r['coverage'] for r in new_list], 2)} "
            f"| {refused}/{total} | {' / '.join(verdicts)} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
