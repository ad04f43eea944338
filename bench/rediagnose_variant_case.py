"""Re-make and re-diagnose single variant-benchmark cases, keeping their bags and results.

    PYTHONPATH=. .venv/bin/python bench/rediagnose_variant_case.py OUT SEED CASES [CLASSES]

CASES comma-separated case numbers of ``gt-twin gap-benchmark --plant variant --seed SEED
--duration 300 --reference-s 900`` (CLASSES comma-separated, default all of
``benchmark.VARIANT_CLASSES``; ``none`` for a ``--classes none`` run): the same two calls as
the benchmark (``learn_reference`` on the case's reference bags, ``diagnose`` of the case
bag, one worker). Writes OUT/bags/ (re-used when present), OUT/case_K.json (verdict, reason,
ranking with significance, noise tests, reference summary), OUT/case_K.npz (the series) and
OUT/case_K.pkl (the Reference and Diagnosis objects, for inspection). docs/gap.md §10,
sessions 6 and 7.
"""

from __future__ import annotations

import json
import pickle
import sys
import time
from pathlib import Path

import numpy as np

from gt_twin.gap import benchmark as B
from gt_twin.gap.data import load_bag
from gt_twin.gap.diagnosis import Options, diagnose, learn_reference
from gt_twin.model.engine import Engine


def main(argv: list[str]) -> int:
    if len(argv) < 3:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    try:
        out, seed = Path(argv[0]), int(argv[1])
        cases = [int(x) for x in argv[2].split(",")]
    except ValueError as exc:
        print(f"rediagnose_variant_case: SEED and CASES are integers ({exc})", file=sys.stderr)
        return 2
    classes = tuple(argv[3].split(",")) if len(argv) > 3 else B.VARIANT_CLASSES
    unknown = [c for c in classes if c not in B.VARIANT_CLASSES]
    if unknown:
        print(f"rediagnose_variant_case: unknown classes {', '.join(unknown)} (have "
              f"{', '.join(B.VARIANT_CLASSES)})", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    for k in cases:
        cs = B.variant_case(seed, k, 300.0, 10.0, classes, 900.0, "span")
        bag_path = out / "bags" / f"{cs.name}_bag"
        t0 = time.perf_counter()
        if bag_path.exists():
            refs = (out / "bags" / f"{cs.name}_ref", out / "bags" / f"{cs.name}_span")
        else:
            refs, bag_path = B.make_variant_case_bags(cs, out)
        sim_s = time.perf_counter() - t0
        eng, opt = Engine(), Options(workers=1)
        ref = learn_reference(refs, eng, None, opt)
        d = diagnose(load_bag(bag_path, eng, None, mode=opt.mode), eng, None, opt,
                     reference=ref)
        with open(out / f"case_{k}.pkl", "wb") as fh:
            pickle.dump({"ref": ref, "d": d}, fh)
        res = {"case": k, "effect": cs.effect, "verdict": d.verdict, "reason": d.reason,
               "ranking": [{**s.brief(), "significant": d.is_significant(s)}
                           for s in d.ranking],
               "tests": d.tests,
               "reference": {a: v for a, v in (d.reference or {}).items()
                             if a != "calibration"},
               "noise": d.noise, "wall_s": time.perf_counter() - t0, "sim_s": sim_s}
        (out / f"case_{k}.json").write_text(json.dumps(res, default=str, indent=1))
        np.savez(out / f"case_{k}.npz", **d.series)
        print(k, cs.effect, d.verdict, f"{time.perf_counter() - t0:.0f} s", d.reason[:150],
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
