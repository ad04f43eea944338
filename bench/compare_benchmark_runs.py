"""Case by case: which verdicts two gap-benchmark runs of the same cases got right.

    python bench/compare_benchmark_runs.py OLD_FOLDER NEW_FOLDER

Both folders are ``gt-twin gap-benchmark --out`` folders of the same seed and cases. A
verdict is right as the benchmark's score counts it (the expected verdict; ``model_form``
also for an expected ``none``). Prints one JSON object: per run the right count over the
oracle-detectable cases (effect-free and out-of-library cases count as detectable, as in
``score``), and the cases gained and lost (case, effect, expected, old and new verdict).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gt_twin.gap.benchmark import is_right  # noqa: E402


def _load(folder: Path, name: str) -> tuple[dict, dict, dict]:
    r = json.loads((folder / "results" / name).read_text())
    t = json.loads((folder / "truth" / name).read_text())
    o = folder / "oracle" / name
    return r, t, (json.loads(o.read_text()) if o.exists() else {})


def compare(old: Path, new: Path) -> dict:
    names = sorted(p.name for p in (new / "results").glob("*.json"))
    missing = [n for n in names if not (old / "results" / n).exists()]
    if missing:
        raise ValueError(f"{old}: no result for {len(missing)} case(s) of {new} "
                         f"(first {missing[0]}): not the same cases")
    out: dict = {"cases": len(names), "gained": [], "lost": []}
    counts = {"old": 0, "new": 0, "detectable": 0}
    for n in names:
        (ro, to, oo), (rn, tn, _) = _load(old, n), _load(new, n)
        if (to["effect"], to.get("magnitude")) != (tn["effect"], tn.get("magnitude")):
            raise ValueError(f"case {n}: the two runs drew different effects "
                             f"({to['effect']} / {tn['effect']}): not the same cases")
        exp = tn["expected"]
        det = bool(oo.get("detectable")) or tn["effect"] == "none" or exp == "unexplained"
        a, b = is_right(ro["verdict"], exp), is_right(rn["verdict"], exp)
        if det:
            counts["detectable"] += 1
            counts["old"] += a
            counts["new"] += b
        if a != b:
            out["gained" if b else "lost"].append(
                {"case": tn["case"], "effect": tn["effect"], "expected": exp,
                 "old": ro["verdict"], "new": rn["verdict"], "detectable": det})
    out["right_detectable"] = counts
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    old, new = Path(argv[0]), Path(argv[1])
    for f in (old, new):
        if not (f / "results").is_dir() or not (f / "truth").is_dir():
            print(f"compare_benchmark_runs: {f}: not a gap-benchmark folder (needs results/ "
                  "and truth/)", file=sys.stderr)
            return 2
    try:
        print(json.dumps(compare(old, new), indent=1))
    except (ValueError, OSError, KeyError, json.JSONDecodeError) as exc:
        print(f"compare_benchmark_runs: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
