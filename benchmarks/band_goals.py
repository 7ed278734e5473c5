"""The picture-quality bands' goals from `siwnet robustness --json` files: the model without bands and
with them, on the same seeds (issue goals: degraded coverage within 0.03 of clean, or refused; clean
MAE and IS90 within 2%; benign changes unmoved).

    python benchmarks/band_goals.py BEFORE-SEED1.json ... -- AFTER-SEED1.json ...
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

DEGRADED = (("fog", 0.6), ("low-light", 0.3), ("blur", 3.0))
ALSO = (("fog", 0.4), ("low-light", 0.5), ("noise", 3.0))


def rows(path: str) -> tuple[dict, dict]:
    result = json.loads(Path(path).read_text())
    return result["clean"], {(row["kind"], row["severity"]): row for row in result["rows"]}


def cell(row: dict) -> str:
    coverage = "-" if row["coverage"] is None else f"{row['coverage']:.3f}"
    return f"{coverage} ({row['refused']}/{row['frames'] + row['refused']} refused)"


def main(argv: list[str]) -> None:
    split = argv.index("--")
    pairs = list(zip(argv[:split], argv[split + 1 :], strict=True))
    kinds = DEGRADED + ALSO
    print(
        "| seed | model | clean MAE | clean IS90 | clean coverage | "
        + " | ".join(f"{k} {s:g}" for k, s in kinds)
        + " |"
    )
    print("|" + "---|" * (5 + len(kinds)))
    for before, after in pairs:
        seed = json.loads(Path(before).read_text())["seed"]
        for name, path in (("without bands", before), ("with bands", after)):
            clean, by_kind = rows(path)
            cells = [cell(by_kind[k]) for k in kinds]
            print(
                f"| {seed} | {name} | {clean['mae']:.4f} | {clean['interval_score']:.4f} | {clean['coverage']:.3f} | "
                + " | ".join(cells)
                + " |"
            )
    print()
    print(
        "| seed | clean MAE change | clean IS90 change | "
        + " | ".join(f"{k} {s:g} within 0.03" for k, s in DEGRADED)
        + " | benign p99 unchanged |"
    )
    print("|" + "---|" * (4 + len(DEGRADED)))
    for before, after in pairs:
        seed = json.loads(Path(before).read_text())["seed"]
        (c0, r0), (c1, r1) = rows(before), rows(after)
        checks = []
        for kind in DEGRADED:
            row = r1[kind]
            held = row["coverage"] is None or row["coverage"] >= c1["coverage"] - 0.03
            shown = "all refused" if row["coverage"] is None else f"{row['coverage']:.3f}"
            checks.append(f"{'yes' if held else 'no'} ({shown})")
        benign = all(r0[k]["change_p99"] == r1[k]["change_p99"] for k in r0 if r0[k]["benign"])
        print(
            f"| {seed} | {c1['mae'] / c0['mae'] - 1:+.1%} | {c1['interval_score'] / c0['interval_score'] - 1:+.1%} | "
            + " | ".join(checks)
            + f" | {'yes' if benign else 'no'} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
