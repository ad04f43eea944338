"""The diagnosis report: one Markdown page and three PNG figures an engineer reads at a glance.

``report.md`` leads with the verdict and why (the candidate's significance conditions in
words, the top-ranked one's failed conditions when it is not the verdict, whether the
gas-path and dynamics analyses agree with the verdict and why not), then HOW FAR (held-out
RMS per channel before / after), the significant candidates, the others (each with why it
does not count), WHERE (regimes, bands, trends, gas-path analysis) and the noise model.
Residuals are shown in % of the measured value, times in s from the bag's start (its start
printed in UTC), effect parameters with their units (:mod:`gt_twin.units`).

``residuals.png``: residuals per channel before (the twin as it is) and after the identified
(else the best) candidate, 5 s means, in %. ``ranking.png``: candidates in the order the
verdict reads them (significant first, by held-out BIC), the verdict's bar highlighted,
the signed held-out BIC gain (symlog: a worse fit reads negative) and the signed shrinkage.
``signatures.png``: lag correlations of the residual with the derivative of the simulated
channel, and the gas-path analysis (greyed out when it is not significant).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gt_twin.gap.data import MEASURED  # noqa: E402
from gt_twin.gap.diagnosis import Diagnosis  # noqa: E402
from gt_twin.gap.scoring import (  # noqa: E402
    ALPHA,
    DBIC_MIN,
    NoiseTest,
    Score,
    significance_checks,
)
from gt_twin.gap.stats import rolling_mean  # noqa: E402
from gt_twin.gap.where import CHI2_GPA  # noqa: E402
from gt_twin.units import effect_param, hms, pct, shrinkage_text, utc  # noqa: E402

# the gas-path component (gt_twin.gap.gpa.GROUPS) whose factors a library effect changes;
# effects not listed are no single component's factor change (sensor, ambient, intake)
EFFECT_COMPONENT = {"compressor_fouling": "compressor", "compressor_seal_wear": "compressor",
                    "igv_offset": "compressor", "turbine_erosion": "turbine",
                    "exhaust_back_pressure": "exhaust diffuser", "combustor_dp": "combustor",
                    "fuel_lhv_drift": "combustor"}
DYNAMIC = ("tc_lag", "heat_soakage", "wrong_J", "wrong_V4")  # change transients only
SIGNATURE_R = 0.3  # |corr| above which where.summary reports a dynamics signature


def _p(x: Any, digits: int = 3, sign: bool = False) -> str:
    """A fraction in % (with the unit), '-' for None."""
    if x is None:
        return "-"
    return pct(float(x), digits, sign)


def _params(p: dict[str, float]) -> str:
    return ", ".join(effect_param(k, v) for k, v in p.items()) or "-"


def _ch(d: Diagnosis) -> tuple[str, ...]:
    """The compared channels of the diagnosis's mode."""
    return tuple(d.info.get("channels") or MEASURED)


def _start_s(d: Diagnosis) -> float | None:
    """Unix time (s) of the bag's first input stamp (the origin of the diagnosis's times)."""
    bag = getattr(d.context, "bag", None)
    return bag.origin_ns / 1e9 if bag is not None and bag.origin_ns else None


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def reading_order(d: Diagnosis) -> list[Score]:
    """Candidates as the verdict reads them: significant ones first, each group by held-out
    BIC (the verdict takes the first significant one)."""
    sig = [s for s in d.ranking if d.is_significant(s)]
    return sig + [s for s in d.ranking if not d.is_significant(s)]


def plot_residuals(d: Diagnosis, path: Path) -> Path:
    s = d.series
    t = s["t"]
    dt = float(np.median(np.diff(s["t"]))) if s["t"].size > 1 else 1.0
    w = max(int(round(5.0 / dt)), 1)
    shown = d.identified or d.best  # what diagnosis.py put into R_best
    best = shown.label if shown else "-"
    fig, axes = plt.subplots(len(_ch(d)), 1, figsize=(11, 10), sharex=True)
    for k, (ax, c) in enumerate(zip(axes, _ch(d), strict=True)):
        r0 = np.where(np.isfinite(s["R0"][:, k]), s["R0"][:, k], np.nan)
        r1 = np.where(np.isfinite(s["R_best"][:, k]), s["R_best"][:, k], np.nan)
        ax.plot(t, 100 * rolling_mean(np.nan_to_num(r0), w), lw=1.0, label="twin as it is")
        ax.plot(t, 100 * rolling_mean(np.nan_to_num(r1), w), lw=1.0,
                label=f"+ {best}" + ("" if d.identified else " (best, not the verdict)"))
        ax.axhline(0.0, color="k", lw=0.5)
        if s["test"].any():
            ax.axvspan(t[s["test"]][0], t[-1], color="0.9", zorder=0)
        tr = s.get("transient")
        if tr is not None and tr.any():
            ax.fill_between(t, 0, 1, where=tr, transform=ax.get_xaxis_transform(),
                            color="tab:orange", alpha=0.08, lw=0)
        ax.set_ylabel(f"{c} residual [%]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"verdict: {d.verdict}  (grey: held-out split, orange: transients; "
                      "5 s means; residual = (measured - simulated) / measured)", fontsize=10)
    t0 = _start_s(d)
    axes[-1].set_xlabel("time from the bag's start [s]" + (f" (start {utc(t0)})" if t0 else ""))
    return _save(fig, path)


def plot_ranking(d: Diagnosis, path: Path) -> Path:
    """Bars in the verdict's reading order (top: first read); colour = what the verdict used."""
    rk = reading_order(d)[:16]
    labels = [s.label for s in rk][::-1]
    gain = [-s.dbic for s in rk][::-1]  # signed: a worse held-out fit is negative
    shr = [s.shrinkage for s in rk][::-1]
    col, edge = [], []
    for s in rk[::-1]:
        if d.identified is not None and s is d.identified:
            col.append("tab:green")
            edge.append("black")
        elif d.is_significant(s):
            col.append("#9fd89f")
            edge.append("none")
        else:
            col.append("0.75")
            edge.append("none")
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 0.42 * len(rk) + 1.9), sharey=True)
    a.barh(labels, gain, color=col, edgecolor=edge, linewidth=1.5)
    a.set_xscale("symlog", linthresh=DBIC_MIN)
    a.set_xlim(1.5 * min(min(gain, default=0.0), -DBIC_MIN),
               2.0 * max(max(gain, default=0.0), 10 * DBIC_MIN))
    a.axvline(0.0, color="k", lw=0.6)
    a.axvline(DBIC_MIN, color="tab:red", lw=0.8, ls="--", label=f"needed: {DBIC_MIN:g}")
    a.legend(fontsize=8, loc="lower right")
    a.set_xlabel("held-out BIC gain over the twin as it is (symlog; < 0: worse)")
    lo = -0.5
    b.barh(labels, np.clip(shr, lo, 1.0), color=col, edgecolor=edge, linewidth=1.5)
    for y, v in enumerate(shr):
        if v < lo:
            b.annotate(f"{100 * v:.0f} %", (lo, y), xytext=(3, -3), textcoords="offset points",
                       fontsize=7)
    b.set_xlim(lo, 1.05)
    b.axvline(0.0, color="k", lw=0.6)
    b.xaxis.set_major_formatter(matplotlib.ticker.PercentFormatter(1.0))
    b.set_xlabel("held-out systematic RMS removed (< 0: worse than no effect)")
    n_sig = sum(d.is_significant(s) for s in rk)
    verdict = d.identified.label if d.identified is not None else d.verdict
    fig.suptitle(f"verdict {verdict} (dark green, outlined); light green: other significant "
                 f"candidates ({max(n_sig - (d.identified is not None), 0)}); grey: not "
                 "significant. Order: significant first, then by held-out BIC", fontsize=9)
    return _save(fig, path)


def plot_signatures(d: Diagnosis, path: Path) -> Path:
    der = d.where.get("derivatives", {})
    gp = d.where.get("gas_path", {})
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    lags = der.get("lags_s", [])
    for c in _ch(d):
        cur = der.get(c, {}).get("curves", {}).get(f"d{c}_sim/dt")
        if cur:
            a.plot(lags, cur, label=c)
    a.axhline(0, color="k", lw=0.5)
    for y in (-SIGNATURE_R, SIGNATURE_R):
        a.axhline(y, color="tab:red", lw=0.6, ls="--")
    a.set_xlabel("lag [s]")
    a.set_ylabel("corr(high-passed residual, d(simulated)/dt) [-]")
    a.legend(fontsize=8)
    a.set_title(f"dynamics signature (reported beyond |r| = {SIGNATURE_R:g}, dashed)",
                fontsize=9)
    comps = gp.get("components") or []
    want = EFFECT_COMPONENT.get(d.identified.effect) if d.identified is not None else None
    sig = bool(gp.get("significant"))
    if comps:
        names = [c["component"] for c in comps][::-1]
        cols = [("tab:green" if c["component"] == want else "tab:blue") if sig else "0.75"
                for c in comps][::-1]
        b.barh(names, [c["explained"] for c in comps][::-1], color=cols)
        b.set_xlim(0, 1)
        b.xaxis.set_major_formatter(matplotlib.ticker.PercentFormatter(1.0))
        b.set_xlabel("share of the steady mean residual pattern explained")
    chi = gp.get("chi2_mean")
    if not comps:
        title = f"gas-path analysis: {gp.get('note', 'not run')}"
    elif sig:
        title = (f"gas-path analysis (single component), chi2 {chi:.0f} > {CHI2_GPA:g}"
                 + (f"\ngreen: the verdict's component ({want})" if want else ""))
    else:
        title = (f"gas-path analysis NOT significant (chi2 {chi:.1f} <= {CHI2_GPA:g}):\n"
                 "no component indicated; the grey bars are fits to noise")
    b.set_title(title, fontsize=9)
    return _save(fig, path)


def _reference_lines(d: Diagnosis) -> list[str]:
    """The reference part: calibration, coverage, where the model-form error lies."""
    r = d.reference
    if r is None:
        return ["**No reference:** the diagnosis cannot separate model-form error of the "
                "twin from an effect (give `--reference BAG`).", ""]
    cov, mf = r["coverage"], r["model_form"]
    ch = ", ".join(f"{c} {v['rms']:.3%} ({v['rms_in_noise']:.1f} noise levels)"
                   for c, v in mf["channels"].items())
    gp = mf.get("gas_path")
    comp = (f"; the gas-path analysis points to {gp['component']} "
            f"({gp['explained']:.0%} of its steady pattern)" if isinstance(gp, dict) else "")
    return ["## Reference (what changed since)", "",
            f"Reference bags: {', '.join(r['bags'])}; twin calibrated by "
            f"{r['calibration'].get('method')} on {r['calibration'].get('points', '-')} "
            f"steady points. Rows outside the reference's load / IGV / ambient range: "
            f"{cov['outside']:.0%}{' (extrapolating)' if cov['extrapolating'] else ''}.", "",
            f"Model-form error (the reference's discrepancy at this bag's operating points, "
            f"RMS in % of the measured value): {ch}; largest in {mf['largest']}{comp}.", ""]


def _checks(d: Diagnosis, s: Score, failed_only: bool = False, most: int = 0) -> str:
    """The significance conditions in words (only the failed ones; at most ``most``)."""
    cs = significance_checks(s, len(d.ranking))
    pick = [c for c in cs if not c.passed] if failed_only else cs
    more = len(pick) - most if most and len(pick) > most else 0
    text = "; ".join(c.text for c in (pick[:most] if more else pick))
    return text + (f" (and {more} more condition{'s' if more > 1 else ''} failed)"
                   if more else "")


def agreement(d: Diagnosis) -> list[str]:
    """Whether the gas-path and dynamics analyses agree with the verdict, and why not."""
    gp = d.where.get("gas_path", {})
    comps = gp.get("components") or []
    eff = d.identified.effect if d.identified is not None else None
    want = EFFECT_COMPONENT.get(eff) if eff else None
    chi = gp.get("chi2_mean")
    L = []
    if not comps:
        L.append(f"Gas-path analysis: not run ({gp.get('note', 'no steady rows')}).")
    elif not gp.get("significant"):
        txt = (f"Gas-path analysis: the steady mean residual is within its standard errors "
               f"(chi2 = {chi:.1f} for {len(_ch(d))} channels; a component is indicated above "
               f"{CHI2_GPA:g}): no component indicated, and the bars in signatures.png are "
               "greyed out as fits to noise.")
        if eff in DYNAMIC:
            txt += f" This agrees with the verdict: {eff} changes transients, not the steady mean."
        elif eff:
            txt += (f" The verdict {eff} rests on the held-out fit of the whole series "
                    "(transients and trends), not on the steady mean.")
        L.append(txt)
    else:
        top = comps[0]
        txt = (f"Gas-path analysis: {top['component']} explains {top['explained']:.0%} of the "
               f"steady residual pattern (chi2 = {chi:.0f} > {CHI2_GPA:g})")
        if eff is None:
            txt += "; the verdict names no library effect."
        elif want == top["component"]:
            txt += f"; this agrees with the verdict {eff} (a {want} change)."
        elif want:
            own = next((c["explained"] for c in comps if c["component"] == want), None)
            txt += (f"; the verdict {eff} is a {want} change, which explains "
                    f"{'-' if own is None else format(own, '.0%')} of that pattern. They differ "
                    "because the gas-path analysis sees only the steady mean at one operating "
                    "point, where several components give similar patterns; the verdict is "
                    "the effect's own held-out fit over the whole bag, the stronger evidence.")
        else:
            txt += (f"; the verdict {eff} is no single component's factor change (a sensor, "
                    "ambient, intake or dynamic effect), so the gas-path analysis can only "
                    "mimic its steady pattern with the nearest component; the verdict is the "
                    "effect's own held-out fit.")
        L.append(txt)
    der = d.where.get("derivatives", {})
    strong = [c for c in _ch(d) if (der.get(c, {}).get("best") or {}).get("corr") is not None
              and abs(der[c]["best"]["corr"]) > SIGNATURE_R]
    if strong:
        txt = (f"Dynamics signature: the high-passed residual of {', '.join(strong)} "
               f"correlates with a rate of change (|r| > {SIGNATURE_R:g}), a sign of missing "
               "dynamics")
        if eff in DYNAMIC:
            txt += f"; this agrees with the verdict {eff}."
        elif eff:
            txt += (f"; the verdict {eff} is a steady effect: the correlation is part of its "
                    "transient response, residuals.png shows what is left after it.")
        else:
            txt += "."
    else:
        txt = (f"Dynamics signature: no channel's high-passed residual correlates with a rate "
               f"of change beyond |r| = {SIGNATURE_R:g}")
        txt += (f"; the dynamic verdict {eff} rests on its held-out fit, which is more "
                "sensitive than the correlation." if eff in DYNAMIC else ".")
    L.append(txt)
    return L


def _failed_noise_tests(d: Diagnosis) -> str:
    """Which channel fails which noise test (scoring.NoiseTest.failures), in words."""
    a = ALPHA / (3 * max(len(d.tests), 1))
    return "; ".join(f"{c} {f}" for c, t in d.tests.items() for f in NoiseTest(**t).failures(a))


def _why(d: Diagnosis) -> list[str]:
    """The verdict's grounds, in words."""
    L = []
    s = d.identified
    first = d.ranking[0] if d.ranking else None
    if s is not None:
        L.append(f"- `{s.label}` ({_params(s.params)}) is the best significant candidate: "
                 f"{_checks(d, s)}.")
        L.append(f"- It removes {shrinkage_text(s.shrinkage)} of the held-out systematic "
                 f"RMS (the part above the noise; raw RMS {_p(s.shrinkage_raw, 1)} lower).")
    elif d.verdict == "unexplained":
        sig = [x for x in d.ranking if d.is_significant(x)]
        if sig:
            L.append(f"- The best significant candidate `{sig[0].label}` removes only "
                     f"{shrinkage_text(sig[0].shrinkage)} of the held-out systematic RMS and "
                     "leaves residuals that are not noise: no library effect explains them.")
        else:
            L.append("- No candidate is significant, but the residuals fail the noise tests: "
                     f"{_failed_noise_tests(d) or 'see the tests in the JSON'}.")
    elif d.verdict == "model_form":
        L.append("- No candidate is significant on the residuals left after the reference's "
                 "model-form error; the calibrated twin's own residuals are not noise, but "
                 "they are the reference's at the same operating points (section Reference): "
                 "structural error of the twin, present before, not a change.")
    else:
        left = " left after the reference's model-form error" if d.reference else ""
        L.append(f"- The residuals{left} pass the noise tests (bias, trend, variance, "
                 "blocks) and no candidate is significant.")
    others = [x for x in d.ranking if x is not s and d.is_significant(x)]
    if s is not None and others:
        nxt = min(others, key=lambda x: x.bic)
        L.append(f"- The other {len(others)} significant candidate"
                 f"{'s fit' if len(others) > 1 else ' fits'} the held-out data worse: the next, "
                 f"`{nxt.label}`, has a held-out BIC {nxt.bic - s.bic:.0f} higher and removes "
                 f"{shrinkage_text(nxt.shrinkage)} of the systematic RMS.")
    if first is not None and first is not s and not d.is_significant(first):
        L.append(f"- Ranked first by held-out BIC, `{first.label}` does not count: "
                 f"{_checks(d, first, failed_only=True)}.")
    if d.alternatives:
        L.append(f"- Not told apart (held-out BIC within {DBIC_MIN:g}): "
                 f"{', '.join(d.alternatives)}; the data fit these as well.")
    return L


def _table(d: Diagnosis, rows: list[Score], why_head: str, failed_only: bool,
           most: int = 0) -> list[str]:
    pos = {id(s): k for k, s in enumerate(d.ranking, 1)}
    L = [f"| BIC rank | candidate | parameters | held-out BIC gain | systematic RMS removed "
         f"| {why_head} |", "|---|---|---|---|---|---|"]
    v = d.identified
    for s in rows:
        mark = " **(verdict)**" if s is v else ""
        why = _checks(d, s, failed_only, most)
        if not failed_only and v is not None and s is not v:
            why = (f"passes every condition; held-out BIC {s.bic - v.bic:.0f} above the "
                   f"verdict's, {shrinkage_text(s.shrinkage)} of the systematic RMS removed")
        L.append(f"| {pos[id(s)]} | {s.label}{mark} | {_params(s.params)} | {-s.dbic:.0f} | "
                 f"{shrinkage_text(s.shrinkage)} | {why} |")
    return L


def markdown(d: Diagnosis, figures: dict[str, str]) -> str:
    i = d.info
    t0 = _start_s(d)
    L = [f"# Gap diagnosis: {Path(i['source']).name or i['source']}", "",
         f"## Verdict: `{d.verdict}`", "", f"{d.reason}.", "",
         "Why:", "", *_why(d), "",
         "Do the analyses agree?", "", *[f"- {x}" for x in agreement(d)], "",
         *([f"**Warning:** {i['bag_warning']}.", ""] if i.get("bag_warning") else []),
         f"Bag: {hms(i['duration_s'])}" + (f" from {utc(t0)}" if t0 else "") +
         f", inputs {i['input_rate_hz']:.3g} Hz, measurements "
         f"{i['measurement_rate_hz']:.3g} Hz, {i['samples']} samples; training split "
         f"{i['train_rows']} rows, held out {i['test_rows']} rows (from {i['split_s']:.0f} s "
         f"after the bag's start). Twin: {i['model'].upper()} ({i.get('mode', 'island')} mode, "
         f"compared {' '.join(_ch(d))}), dstep {i['dstep']} s; diagnosis wall time "
         f"{i['wall_s']:.1f} s on {i['workers']} workers. Residuals are (measured - simulated) "
         "/ measured, in % of the measured value; the noise level is the residual's standard "
         "deviation when the twin is right.", ""]
    L += _reference_lines(d)
    hf = d.how_far()
    if hf:
        L += ["## How far (held-out split)", "",
              f"`{hf['label']}` with {_params(hf['params'])}: "
              f"{shrinkage_text(hf['shrinkage'])} of the systematic RMS removed (raw RMS "
              f"{_p(hf['shrinkage_raw'], 1)} lower).", "",
              "| channel | RMS before | RMS after | noise level | raw RMS change | "
              "systematic part removed |", "|---|---|---|---|---|---|"]
        for c, v in hf["per_channel"].items():
            L.append(f"| {c} | {_p(v['rms_before'])} | {_p(v['rms_after'])} | "
                     f"{_p(v['noise'])} | {_p(-v['shrinkage_raw'], 1, sign=True)} | "
                     f"{shrinkage_text(v['shrinkage'])} |")
        L.append("")
    order = reading_order(d)
    sig = [s for s in order if d.is_significant(s)]
    rest = [s for s in order if not d.is_significant(s)]
    L += ["## Significant candidates", ""]
    L += (_table(d, sig, "why it counts", False) if sig
          else ["None: no candidate passes every condition (below, what each one misses)."])
    L += ["", "## The other candidates (not significant)", ""]
    L += _table(d, rest, "why it does not count", True, most=2) if rest else ["None."]
    L += ["", "A candidate counts when its training fit beats chance (Bonferroni over the "
          "candidates), it changes the prediction materially, its held-out BIC is at least "
          f"{DBIC_MIN:g} lower and its held-out RMS shrinks, and, for fits that can trade "
          "input noise for fit (filters, inertia, volumes, lags), when it gains 3 times more "
          "than on effect-free copies of the bag. BIC rank: order by held-out BIC alone.", "",
          f"![ranking]({figures['ranking']})", "", "## Where", ""]
    L += [f"- {x}" for x in d.where.get("summary", [])] or ["- nothing stands out"]
    rg = d.where.get("regimes", {})
    if rg:
        L += ["", f"Transient fraction of the rows: {rg['transient_fraction']:.0%}. Residuals "
              "in % of the measured value.", "",
              "| channel | steady mean | steady RMS | transient mean | transient RMS | "
              "noise level | trend (GLS) |", "|---|---|---|---|---|---|---|"]
        for c in _ch(d):
            st, tr = rg["steady"][c], rg["transient"][c]
            tn = d.tests[c]
            L.append(f"| {c} | {_p(st['mean'], sign=True)} | {_p(st['rms'])} | "
                     f"{_p(tr['mean'], sign=True)} | {_p(tr['rms'])} | "
                     f"{_p(d.noise[c]['total'])} | {_p(tn['trend_per_h'], sign=True)}/h +- "
                     f"{_p(tn['trend_se'])}/h |")
    bands = d.where.get("bands", {}).get("load", [])
    if bands:
        L += ["", "Mean residual by load band (load in % of the design output):", "",
              "| load band | rows | " + " | ".join(_ch(d)) + " |",
              "|---|---|" + "---|" * len(_ch(d))]
        for b in bands:
            L.append(f"| {100 * b['band'][0]:.0f}-{100 * b['band'][1]:.0f} % | {b['rows']} | " +
                     " | ".join(_p(b[c]["mean"], sign=True) for c in _ch(d)) + " |")
    gp = d.where.get("gas_path", {})
    comps = gp.get("components") or []
    if comps and gp.get("significant"):
        L += ["", "Gas-path analysis of the steady mean residual (change of the correction "
              f"factors, single component; chi2 of the mean = {gp.get('chi2_mean', 0):.0f}; "
              "ordered by the fit's chi2, with a cost for each added factor):",
              "", "| component | change +- s.e. | share of the pattern explained |",
              "|---|---|---|"]
        for c in comps:
            ch = ", ".join(f"{k} {v:+.3%} +- {c['std_error'][k]:.3%}"
                           for k, v in c["change"].items())
            L.append(f"| {c['component']} | {ch} | {c['explained']:.0%} |")
    L += ["", f"![residuals]({figures['residuals']})", "",
          f"![signatures]({figures['signatures']})", "", "## Noise model", "",
          "Standard deviation of the residual when the twin is right, in % of the measured "
          "value.", "",
          "| channel | white (high-pass) | total (incl. propagated input noise) | "
          "low-frequency gain |", "|---|---|---|---|"]
    for c in _ch(d):
        n = d.noise[c]
        L.append(f"| {c} | {_p(n['white'])} | {_p(n['total'])} | "
                 f"{n['low_frequency_gain']:.1f} |")
    L.append("")
    return "\n".join(L)


def write_report(d: Diagnosis, out: str | Path) -> dict[str, str]:
    """Write report.md and the PNGs into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figs = {"residuals": "residuals.png", "ranking": "ranking.png",
            "signatures": "signatures.png"}
    plot_residuals(d, out / figs["residuals"])
    plot_ranking(d, out / figs["ranking"])
    plot_signatures(d, out / figs["signatures"])
    md = out / "report.md"
    md.write_text(markdown(d, figs))
    return {"markdown": str(md), **{k: str(out / v) for k, v in figs.items()}}
