"""What the verdict's 90 % shrinkage rule costs: re-decide finished gap-benchmark cases at
other values of ``gt_twin.gap.scoring.SHRINK_HIGH`` and score them with the benchmark's
own :func:`gt_twin.gap.benchmark.score` (docs/gap.md "Session 8").

Only one kind of verdict depends on SHRINK_HIGH (``scoring.verdict``): ``unexplained``
because the best significant candidate removes less than SHRINK_HIGH of the systematic RMS
and leaves residuals that are not noise. Significance does not depend on it (its
``explains`` check uses SHRINK_NOISE), so such a case becomes that candidate's effect when
its shrinkage reaches the new value; every other verdict stays. No diagnosis is re-run.

    python bench/rescore_shrink_rule.py FOLDER [FOLDER ...] [--values 0.9 0.85 0.8 0.75]
                                        [--misses]

Prints one JSON object: per value, top-1 on oracle-detectable cases, false alarms on
effect-free cases, and the cases whose verdict changed (folder, case, truth, new verdict,
shrinkage). ``--misses`` adds the oracle-detectable cases the verdict got wrong, counted
by (truth, verdict), each with the true effect's best-ranked candidate (held-out dBIC,
shrinkage, material) and the oracle's signature size (noise levels).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gt_twin.gap import scoring  # noqa: E402
from gt_twin.gap.benchmark import is_right, score  # noqa: E402

PARTIAL = "the best candidate "  # scoring.verdict's reason for this kind of unexplained


def partial_best(result: dict) -> dict | None:
    """The ranking entry of the best significant candidate of an ``unexplained`` verdict
    that failed only the shrinkage rule, or None."""
    reason = result.get("reason", "")
    if result.get("verdict") != "unexplained" or not reason.startswith(PARTIAL):
        return None
    label = reason[len(PARTIAL):].split(" removes only ")[0]
    hit = [s for s in result.get("ranking", []) if s.get("label") == label]
    if not hit:
        raise SystemExit(f"case {result.get('case')}: candidate {label!r} of the reason is "
                         "not in its ranking")
    return hit[0]


def rescore(folders: list[Path], value: float) -> dict:
    changed = []
    with tempfile.TemporaryDirectory() as tmp:
        copies = []
        for k, f in enumerate(folders):
            dst = Path(tmp) / f"{k}_{f.name}"
            for sub in ("truth", "oracle"):
                if (f / sub).is_dir():
                    shutil.copytree(f / sub, dst / sub)
            if (f / "benchmark.json").exists():
                shutil.copy(f / "benchmark.json", dst / "benchmark.json")
            (dst / "results").mkdir(parents=True)
            for p in sorted((f / "results").glob("*.json")):
                r = json.loads(p.read_text())
                best = partial_best(r)
                if best is not None and best["shrinkage"] >= value:
                    truth = json.loads((f / "truth" / p.name).read_text())
                    changed.append({"folder": str(f), "case": r.get("case"),
                                    "truth": truth.get("effect"), "verdict": best["effect"],
                                    "shrinkage": round(best["shrinkage"], 3)})
                    r = {**r, "verdict": best["effect"]}
                (dst / "results" / p.name).write_text(json.dumps(r))
            copies.append(dst)
        s = score(copies)
    return {"shrink_high": value, "top1_accuracy_detectable": s["top1_accuracy_detectable"],
            "detectable_cases": s["detectable_cases"],
            "false_alarm_rate": s.get("false_alarm_rate"), "changed": changed}


def misses(folders: list[Path]) -> dict:
    """Oracle-detectable cases whose verdict is wrong (the benchmark's rule: right when equal
    to the expected verdict, or ``model_form`` for an expected ``none``)."""
    rows, counts = [], {}
    for f in folders:
        for p in sorted((f / "results").glob("*.json")):
            r = json.loads(p.read_text())
            t = json.loads((f / "truth" / p.name).read_text())
            o = json.loads((f / "oracle" / p.name).read_text()) \
                if (f / "oracle" / p.name).exists() else {}
            exp, got = t["expected"], r["verdict"]
            if is_right(got, exp) or \
                    not (o.get("detectable") or t["effect"] == "none" or exp == "unexplained"):
                continue
            key = f"{t['effect']} -> {got}"
            counts[key] = counts.get(key, 0) + 1
            true = [s for s in r.get("ranking", []) if s.get("effect") == t["effect"]]
            rows.append({"folder": str(f), "case": r.get("case"), "truth": t["effect"],
                         "verdict": got, "oracle_material": o.get("material"),
                         "true_candidate": None if not true else {
                             k: true[0].get(k) for k in ("label", "dbic", "shrinkage",
                                                         "material")}})
    return {"count": len(rows), "by_truth_and_verdict": dict(sorted(counts.items())),
            "cases": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path, help="gap-benchmark --out folders")
    ap.add_argument("--values", nargs="+", type=float,
                    default=[scoring.SHRINK_HIGH, 0.85, 0.8, scoring.SHRINK_NOISE])
    ap.add_argument("--misses", action="store_true",
                    help="also list the oracle-detectable cases the verdict got wrong")
    a = ap.parse_args()
    for f in a.folders:
        if not (f / "results").is_dir() or not (f / "truth").is_dir():
            raise SystemExit(f"{f}: not a gap-benchmark folder (needs results/ and truth/)")
    for v in a.values:
        if not 0.0 < v <= 1.0:
            raise SystemExit(f"--values {v}: must be in (0, 1]")
    out = {"folders": [str(f) for f in a.folders],
           "rescored": [rescore(a.folders, v) for v in a.values]}
    if a.misses:
        out["misses"] = misses(a.folders)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
