"""``gt-twin uci``: the gap analysis on real plant data (UCI gas-turbine data set, id 551).

Reads ``gt_2011.csv`` ... ``gt_2015.csv`` from ``--data`` (default
``../shared/data/uci_gas_turbine_emissions`` next to the repository, or ``$GT_TWIN_UCI_DATA``;
download from the UCI Machine Learning Repository, DOI 10.24432/C5WC95, CC BY 4.0,
Kaya, Tüfekci & Uzun 2019), re-designs the twin for that unit, fits on 2011-2013 and
diagnoses 2014-2015 (docs/gap.md), then finds the events in time (change points of the
reference-relative residual, what changed at each; docs/uci.md). ``--withhold dP_filter``
(``P_back``) runs everything without AFDP (GTEP) and only afterwards scores the events
against that channel's own steps. ``--json`` keys: ``data``, ``design``, ``calibration``,
``noise``, ``baseline_yearly``, ``drift``, ``ranking`` [{``effect``, ``params``, ``shrinkage``,
``dbic``, ``per_channel``}], ``combined``, ``combined_yearly``, ``where``, ``events``
[{``kind`` ("step" | "slope"), ``row``, ``year``, ``approx_date``, ``effect``
(= ``verdict``), ``size`` (a step: fraction; a slope: change of slope, fraction per 1000
rows), ``z``, ``interval_rows``, ``at_gap``, ``excursion``, ``ranking``, ...; a slope also
``slope_before/after_per_1000_rows``, ``slope_before/after_per_year``,
``slope_change_se_per_year``, ``jump``, ``at_step_event``}], ``score`` (the withheld
channels' scores, null without ``--withhold``), ``event_analysis`` {``method``,
``verdicts``, ``slope_verdicts``, ``stable_stretches``, ``step_2013_2014``,
``noise_vs_baselines``, ``detectability_reference``, ``slope_detectability_reference``,
``witness``, ``withheld``, ``gaps``, ``per_channel``},
``limits``, ``report`` (with ``--report``/``--out DIR``), ``wall_s``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from gt_twin.commands._common import progress

NAME = "uci"
HELP = "gap analysis on the UCI gas-turbine plant data (fit 2011-2013, diagnose 2014-2015)"

LIMITS = [
    "No fuel flow: heat rate and thermal efficiency cannot be checked, and the split between "
    "air flow and component efficiencies at the design point rests on the assumed "
    "compressor efficiency and losses.",
    "No timestamps: only the order of the rows and the year; the fired-hour scale is the row "
    "count (one row = one hour above ~100 MWh), so washes and outages are invisible except "
    "as jumps, and degradation per calendar time cannot be separated from per fired hour.",
    "No compressor delivery temperature (T3), no IGV angle, no shaft speed: compressor "
    "efficiency is seen only through CDP, TAT and output; the IGV position is inferred from "
    "the exhaust-temperature control.",
    "TIT is a value calculated by the controller (probably from TAT and CDP), not a "
    "measurement; using it as the firing temperature ties the twin to the controller's own "
    "model, and its scale below the firing limit is fitted.",
    "Hourly means: transients, lags and sensor dynamics are averaged out; the dynamic "
    "effects of the library cannot be seen. Rows below ~100 MWh were removed by the "
    "publishers (no start-ups, no low load).",
    "Another machine than the PG9171E (output up to 180 MW): the generic maps are kept, so "
    "part of the residual is map structure, not an effect.",
    "CDP is taken as absolute pressure in bar; if it is gauge the pressure ratio is ~7 % "
    "higher; the relative residuals change little because the design point is re-fitted.",
]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", default=None,
                   help="folder with gt_2011.csv ... gt_2015.csv (default: "
                        "../shared/data/uci_gas_turbine_emissions or $GT_TWIN_UCI_DATA)")
    p.add_argument("--report", "--out", dest="report", default=None,
                   help="write report.md and PNGs into this folder")
    p.add_argument("--withhold", action="append", default=[], choices=["dP_filter", "P_back"],
                   help="run the diagnosis without this channel (AFDP / GTEP), then score the "
                        "events against its own steps (repeatable)")


def _plot(res: dict, out: Path) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from gt_twin.gap import uci as U
    from gt_twin.gap.stats import rolling_mean

    s = res["series"]
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    w = 168  # one week of rows
    for j, (ax, c) in enumerate(zip(axes, U.CHANNELS, strict=True)):
        for key, lab in (("R0", "fitted twin"), ("R_best", "+ combined effects")):
            r = np.nan_to_num(s[key][:, j])
            ax.plot(s["hours"] / 1000.0, 100 * rolling_mean(r, w), lw=0.8, label=lab)
        ax.axhline(0, color="k", lw=0.5)
        edge = s["hours"][np.searchsorted(s["year"], U.TEST_YEARS[0])] / 1000.0
        ax.axvspan(edge, s["hours"][-1] / 1000.0, color="0.9", zorder=0)
        ax.set_ylabel(f"{c} residual %")
    axes[0].legend(fontsize=8)
    axes[0].set_title("UCI plant: residuals (1-week means of rows); grey = held-out 2014-2015",
                      fontsize=10)
    axes[-1].set_xlabel("fired hours (rows) / 1000")
    fig.tight_layout()
    p1 = out / "uci_residuals.png"
    fig.savefig(p1, dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(7, 4))
    rk = res["ranking"]
    ax.barh([r["effect"] for r in rk][::-1], [r["shrinkage"] for r in rk][::-1])
    if res["combined"]:
        ax.axvline(res["combined"]["shrinkage"], color="tab:red", ls="--", label="combined")
        ax.legend(fontsize=8)
    ax.set_xlabel("held-out (2014-2015) shrinkage of the noise-weighted RMS")
    fig.tight_layout()
    p2 = out / "uci_ranking.png"
    fig.savefig(p2, dpi=90)
    plt.close(fig)
    return {"residuals": str(p1), "ranking": str(p2)}


def _markdown(res: dict, figs: dict[str, str]) -> str:
    d = res["design"]
    ref = d["reference"]
    L = ["# UCI plant data: the gap of a re-designed twin", "",
         f"Data: {res['data']['rows']} hourly rows, fit {res['data']['train_years']} "
         f"({res['data']['train_rows']} rows), held out {res['data']['test_years']} "
         f"({res['data']['test_rows']} rows). Source: UCI data set 551 (Kaya, Tüfekci, Uzun "
         "2019, CC BY 4.0).", "", "## Re-designed twin", ""]
    L += [f"- {n}" for n in d["notes"]]
    L += [f"- reference (base-load medians): AT {ref['AT']:.1f} degC, AP {ref['AP']:.0f} mbar, "
          f"AH {ref['AH']:.0f} %, TEY {ref['TEY']:.1f} MW, CDP {ref['CDP']:.2f} bar, TAT "
          f"{ref['TAT']:.1f} degC, GTEP {ref['GTEP']:.1f} mbar, AFDP {ref['AFDP']:.2f} mbar",
          "- off-design calibration on the training years: "
          + ", ".join(f"{k} {v:.3g}" for k, v in res["calibration"]["off_design"].items()),
          "", "## Candidates (fitted on 2011-2013, scored on 2014-2015)", "",
          "| effect | parameters | shrinkage | dBIC | CDP RMS | TAT RMS | TEY RMS |",
          "|---|---|---|---|---|---|---|"]
    rows = [(r["effect"], r) for r in res["ranking"]]
    if res["combined"]:
        rows.append((f"**forward selection**: {res['combined']['effect']}", res["combined"]))
    for name, r in rows:
        pc = r["per_channel"]
        par = r["params"]
        ps = ", ".join(f"{k} {v:.3g}" for k, v in par.items()) if all(
            isinstance(v, float) for v in par.values()) else "; ".join(
            f"{e}: " + ", ".join(f"{k} {v:.3g}" for k, v in p.items()) for e, p in par.items())
        L.append(f"| {name} | {ps} | {r['shrinkage']:.1%} | {r['dbic']:.0f} | " +
                 " | ".join(f"{pc[c]['rms_before']:.2%} -> {pc[c]['rms_after']:.2%}"
                            for c in ("CDP", "TAT", "TEY")) + " |")
    L += ["", "Mean residual per year (fitted twin / with the combined effects):", "",
          "| year | rows | CDP | TAT | TEY |", "|---|---|---|---|---|"]
    for y, v in res["baseline_yearly"].items():
        w = (res["combined_yearly"] or {}).get(y, v)
        L.append(f"| {y} | {v['rows']} | " + " | ".join(
            f"{v[c]:+.2%} / {w[c]:+.2%}" for c in ("CDP", "TAT", "TEY")) + " |")
    dr = res["drift"]
    L += ["", "Fitted twin: step of the mean residual at the 2013/2014 boundary (1000 rows each "
          "side) and linear trends per 1000 fired hours:", "",
          "| channel | step | trend 2011-2013 | trend 2014-2015 |", "|---|---|---|---|"]
    for c in ("CDP", "TAT", "TEY"):
        L.append(f"| {c} | {dr['step'][c]:+.2%} | {dr['trend_train_per_kh'][c]:+.3%} | "
                 f"{dr['trend_test_per_kh'][c]:+.3%} |")
    L += ["", "Mean held-out residual of the fitted twin by load band:", "",
          "| TEY band, MW | rows | CDP | TAT | TEY |", "|---|---|---|---|---|"]
    for b in res["where"]["baseline_test"]["load_MW"]:
        L.append(f"| {b['band'][0]:.0f}-{b['band'][1]:.0f} | {b['rows']} | " +
                 " | ".join(f"{b[c]:+.2%}" for c in ("CDP", "TAT", "TEY")) + " |")
    L += ["", f"![residuals]({Path(figs['residuals']).name})", "",
          f"![ranking]({Path(figs['ranking']).name})", "", "## What the data can and cannot show",
          ""] + [f"- {x}" for x in res["limits"]]
    return "\n".join(L) + "\n"


def run(args: argparse.Namespace) -> dict[str, Any]:
    import time

    from gt_twin.gap import uci as U
    from gt_twin.gap import uci_events, uci_fit
    from gt_twin.gap import uci_report as R

    t0 = time.perf_counter()
    cols = tuple(dict.fromkeys(U.WITHHOLD[w] for w in args.withhold))
    res = uci_fit.analyse(args.data, progress=progress, withhold=cols)
    ev = uci_events.analyse_events(res["series"]["state"], cols, progress=progress)
    res["limits"] = LIMITS
    if args.report:
        out = Path(args.report)
        out.mkdir(parents=True, exist_ok=True)
        figs = _plot(res, out)
        figs |= R.plot_events(res, ev, out)
        md = out / "report.md"
        md.write_text(_markdown(res, figs) + "\n" + R.markdown(ev, figs))
        res["report"] = {"markdown": str(md), **figs}
    ev.pop("series")
    for e in ev["events"]:
        e["effect"] = e["verdict"]  # the contract's key (../shared/design/contracts.md)
    res["events"] = ev.pop("events")
    res["score"] = ev["withheld"]
    res["event_analysis"] = ev
    res.pop("series")
    res["wall_s"] = time.perf_counter() - t0
    comb = res["combined"]
    lines = [f"uci: {res['data']['rows']} rows; fitted twin held-out RMS " + ", ".join(
        f"{c} {v['rms_before']:.2%}" for c, v in res["ranking"][0]["per_channel"].items())]
    for r in res["ranking"]:
        lines.append(f"  {r['effect']:24s} shrinkage {r['shrinkage']:6.1%}  dBIC "
                     f"{r['dbic']:12.0f}  {r['params']}")
    if comb:
        lines.append(f"  combined: {comb['effect']}: shrinkage {comb['shrinkage']:.1%}")
    lines += R.summary_lines(ev, res["events"])
    res["summary"] = "\n".join(lines)
    return res
