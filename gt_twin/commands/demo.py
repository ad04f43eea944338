"""``gt-twin demo``: the README's main job.

Everything runs in the twin's operating mode (``--mode``, default ``grid``: the measured n
is a boundary condition and the generator power Ngen a compared channel).

1. Replays a bundled plant bag (default ``bags/case_a``) through the twin (ICV model,
   default correction factors) and records its residuals and fault-warning levels.
2. Runs the calibrator once on that data (steady windows -> MIDBO + polish -> held-out
   check) exactly as ``calibrator_node`` does, and writes the calibration record.
3. Replays the bag again with the new calibration (only if it was accepted).
4. Diagnoses what changed since a healthy reference of the same unit (``gt-twin diagnose
   BAG --reference REF``; default ``bags/case_a_ref``, case_a's day without the effect): the
   twin is calibrated on the reference and its model-form error learned there; which
   unmodelled effect explains the change and how far the residuals shrink with it. The
   fault warnings against the same reference (``gt-twin replay BAG --reference REF``) give
   the first warning. Without a reference (``--reference none``) the diagnosis runs on the
   default factors and cannot separate model-form error from an effect.
5. Solves the paper's Table 7 case and draws the maps.
Everything goes to ``--out`` with a Markdown report (``report.md``) and PNG figures.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from gt_twin.model.layout import MODES, measured_for

NAME = "demo"
HELP = "replay a bundled bag through the twin and the calibrator; write a report"
DEFAULT_BAG = Path(__file__).resolve().parents[2] / "bags" / "case_a"
DEFAULT_REFERENCE = DEFAULT_BAG.with_name("case_a_ref")  # case_a's command without the effect


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="demo_out", help="output folder")
    p.add_argument("--bag", default=str(DEFAULT_BAG), help="plant bag to replay")
    p.add_argument("--seed", type=int, default=0, help="optimizer seed")
    p.add_argument("--mode", choices=MODES, default="grid",
                   help="operating mode of twin, calibrator and diagnosis")
    p.add_argument("--reference", default=None, metavar="REF_BAG",
                   help="healthy bag of the same unit the diagnosis and the fault warnings "
                        "compare against (default: bags/case_a_ref with the default bag, "
                        "none otherwise); 'none': no reference")


def reference_of(args: argparse.Namespace) -> Path | None:
    """The demo's reference bag: ``--reference``, else the bundled one for the default bag."""
    ref = args.reference
    if ref is None:
        return DEFAULT_REFERENCE if Path(args.bag).resolve() == DEFAULT_BAG else None
    if str(ref).lower() == "none":
        return None
    if not Path(ref).exists():
        raise FileNotFoundError(f"reference bag {ref} not found")
    return Path(ref)


def first_warning(res: Any) -> dict[str, Any] | None:
    """The first alarm raised by the reference detectors of a replay (its JSON event), or
    None; several raised in the same block are joined in ``texts``."""
    events = [e for e in ((res.monitor or {}).get("alarms") or {}).get("history", [])
              if e.get("event") == "raised"]
    if not events:
        return None
    t0 = min(e["t_s"] for e in events)
    return {"t_s": t0, "texts": [e["text"] for e in events if e["t_s"] == t0]}


def _rms_line(label: str, rms: dict[str, float], channels: tuple[str, ...]) -> str:
    return f"| {label} | " + " | ".join(f"{100 * rms[c]:.3f}" for c in channels) + " |"


def run(args: argparse.Namespace) -> dict[str, Any]:
    from gt_twin.calibration.runtime import CalibratorConfig, CalibratorRuntime
    from gt_twin.cli import build_parser
    from gt_twin.commands._common import progress
    from gt_twin.model.correction import CorrectionFactors
    from gt_twin.twin.replay import replay
    from gt_twin.units import effect_param, hms, shrinkage_text, utc

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bag = Path(args.bag)
    if not bag.exists():
        raise FileNotFoundError(f"bag {bag} not found (run from the repository or pass --bag)")

    progress(f"[1/5] replaying {bag} through the twin (default factors)")
    mode = args.mode
    MEASURED = measured_for(mode)
    before = replay(bag, out=out / "before", mode=mode)
    progress(f"[2/5] calibrator: steady windows of {bag} -> MIDBO + polish -> held-out check")
    rec_dir = out / "recording"  # the calibrator reads a folder of bags, as recorded
    shutil.rmtree(rec_dir, ignore_errors=True)
    rec_dir.mkdir()
    shutil.copytree(bag, rec_dir / bag.name)
    cfg = CalibratorConfig(bag_path=str(rec_dir), record_path=str(out / "calibration.yaml"),
                           seed=args.seed, min_points=4, mode=mode)
    outcome = CalibratorRuntime(cfg).run_once(CorrectionFactors())
    after = None
    if outcome.accepted:
        progress("[3/5] replaying again with the accepted calibration")
        after = replay(bag, correction=outcome.record_path, out=out / "after", mode=mode)
    else:
        progress(f"[3/5] calibration not accepted: {outcome.reason}")
    ref = reference_of(args)
    from gt_twin.gap.diagnosis import Options, diagnose_bag, make_pool
    from gt_twin.gap.report import write_report
    from gt_twin.progress import ProgressExecutor

    warn = None
    if ref is not None:
        progress(f"[4/5] what changed since the reference {ref}: fault warnings, then the "
                 "gap diagnosis")
        watched = replay(bag, reference=ref, mode=mode, report=False)
        warn = first_warning(watched)
    else:
        progress(f"[4/5] sim-to-real gap of {bag} (no reference: default factors)")
    opt = Options(mode=mode)
    with make_pool(opt.workers) as pool:
        gap = diagnose_bag(bag, options=opt, references=[ref] if ref is not None else (),
                           executor=ProgressExecutor(pool, desc="demo: candidate fits",
                                                     unit="fit",
                                                     label=lambda task: task[1].label))
    gap_files = write_report(gap, out / "gap")
    gap_best = gap.how_far()
    gref = gap.reference
    progress("[5/5] steady state at the paper's Table 7 inputs and the maps")
    parser = build_parser()
    steady = parser.parse_args(["steady"])
    steady_res = steady._run(steady)
    maps = parser.parse_args(["maps", "--out", str(out)])
    maps_res = maps._run(maps)

    sb = before.summary()
    sa = after.summary() if after else None
    lines = [
        "# gt_twin demo", "",
        f"Bag: `{bag}` ({sb['samples']} measurement samples, {hms(sb['duration_s'])} from "
        f"{utc(before.start_ns / 1e9)}), replayed in-process through the ICV twin at "
        f"{sb['realtime_factor']:.0f}x real time. Times below are seconds from the bag's "
        "start.", "",
        "## Residual RMS (% of the measured value)", "",
        "| twin | " + " | ".join(MEASURED) + " |", "|---|" + "---|" * len(MEASURED),
        _rms_line("default factors", sb["residual_rms"], MEASURED),
    ]
    if sa:
        lines.append(_rms_line("after calibration", sa["residual_rms"], MEASURED))
    det = sb.get("detectors", {})  # times are seconds from the bag's first plant stamp
    lines += ["", "## Fault-warning detectors (default factors)", "",
              "| channel | max level | first WARN (s) | first ERROR (s) | in alarm (s) |",
              "|---|---|---|---|---|"]
    def rel(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    lines += [f"| {c} | {d['max']} | {rel(d['first_warn_s'])} | {rel(d['first_error_s'])} | "
              f"{d['alarm_s']:.0f} |" for c, d in det.items()]
    lines += ["",
              "## Calibrator", "",
              f"- accepted: **{outcome.accepted}** — {outcome.reason}",
              f"- steady points: {outcome.n_fit} fit, {outcome.n_holdout} held out",
              f"- held-out objective F: current {outcome.heldout_current}, "
              f"new {outcome.heldout_new}",
              f"- record: `{outcome.record_path}`" if outcome.accepted else "- no record written",
              "", "| factor | value (multiplier, -) |", "|---|---|"]
    factors = outcome.factors.as_dict() if outcome.factors else {}
    lines += [f"| {k} | {v:.5f} |" for k, v in factors.items()]  # multipliers [-]
    if ref is not None:
        cov, mf = gref["coverage"], gref["model_form"]
        cal = gref["calibration"]
        lines += ["", f"## What changed since the reference (`gt-twin diagnose {bag.name} "
                  f"--reference {ref.name}`)", "",
                  f"Reference: `{ref}`, a healthy period of the same unit (here: case_a's "
                  "day without the effect, bags/README.md). The twin is calibrated on the "
                  f"reference ({cal.get('method')}, {cal.get('points', '-')} steady points; "
                  "not the calibration above, which was fitted on the faulty bag and absorbs "
                  "part of the effect) and the model-form error it keeps there is learned as "
                  "a function of the operating point; the diagnosis asks what changed since. "
                  "Without a reference the diagnosis cannot separate the twin's model-form "
                  "error from an effect (`--reference none` shows that run).", "",
                  f"- verdict: **{gap.verdict}** — {gap.reason}",
                  f"- coverage: {cov['outside']:.0%} of the rows outside the reference's "
                  "load / IGV / ambient range" + (" (extrapolating)" if cov["extrapolating"]
                                                  else ""),
                  f"- model-form error (the reference's, at this bag's operating points): "
                  f"largest in {mf['largest']} ({mf['channels'][mf['largest']]['rms']:.3%} "
                  "RMS)"]
        if warn is not None:
            lines.append(f"- first fault warning against the reference (`gt-twin replay "
                         f"{bag.name} --reference {ref.name}`): {warn['t_s']:.1f} s — "
                         + "; ".join(warn["texts"]))
        else:
            lines.append("- fault warnings against the reference: none raised")
    else:
        lines += ["", "## Sim-to-real gap (no reference; default factors)", "",
                  f"- verdict: **{gap.verdict}** — {gap.reason}"]  # says: no reference
    if gap_best:
        lines.append(f"- {gap_best['label']}: " + ", ".join(
            effect_param(k, v) for k, v in gap_best["params"].items()) +
            f"; held-out systematic residual removed: {shrinkage_text(gap_best['shrinkage'])}")
        lines += ["", "| channel | held-out RMS before (%) | after (%) |", "|---|---|---|"]
        lines += [f"| {c} | {100 * v['rms_before']:.3f} | {100 * v['rms_after']:.3f} |"
                  for c, v in gap_best["per_channel"].items()]
    lines += ["", f"Full report: `{Path(gap_files['markdown']).relative_to(out)}`", ""]
    lines += ["", "## Replay reports (measured vs simulated vs residual)", ""]
    for label, res in (("default factors", before), ("after calibration", after)):
        if res is not None and res.report:
            lines.append(f"![{label}]({Path(res.report).relative_to(out)})")
    lines += ["", "## Steady state at the paper's Table 7 inputs (default factors)", "",
              "```", steady_res["summary"], "```", ""]
    lines += [f"![{Path(f).stem}]({Path(f).name})" for f in maps_res["files"]]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    summary = "\n".join([
        f"{mode} mode; residual RMS % ({' '.join(MEASURED)}):",
        "  default factors:   " + " ".join(f"{100 * sb['residual_rms'][c]:.3f}"
                                           for c in MEASURED),
        ("  after calibration: " + " ".join(f"{100 * sa['residual_rms'][c]:.3f}"
                                            for c in MEASURED)) if sa else
        f"  calibration not accepted: {outcome.reason}",
        (f"since the reference {ref}: " if ref is not None else
         "sim-to-real gap (no reference): ") + gap.verdict + (
            f" ({gap_best['label']}, " + ", ".join(effect_param(k, v) for k, v in
                                                   gap_best["params"].items())
            + f", shrinkage {shrinkage_text(gap_best['shrinkage'])})" if gap_best else ""),
        *([f"  coverage: {gref['coverage']['outside']:.0%} of the rows outside the "
           "reference's range"] if gref else []),
        *([f"first warning against the reference: {warn['t_s']:.1f} s: "
           + "; ".join(warn["texts"])] if warn else []),
        f"report: {report}"])
    return {"report": str(report), "bag": str(bag), "mode": mode, "before": sb, "after": sa,
            "calibration": {"accepted": outcome.accepted, "reason": outcome.reason,
                            "factors": factors or None,
                            "heldout_current": outcome.heldout_current,
                            "heldout_new": outcome.heldout_new},
            "gap": {"verdict": gap.verdict, "reason": gap.reason, "how_far": gap_best,
                    "reference": str(ref) if ref is not None else None,
                    "coverage": gref["coverage"] if gref else None,
                    "report": gap_files},
            "first_warning": warn,
            "steady": steady_res, "files": maps_res["files"], "summary": summary}
