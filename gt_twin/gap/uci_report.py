"""The UCI events report: residuals over five years with the events marked, the events table.

Human-facing units: residuals in %, power in MW, filter / exhaust pressure in mbar.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gt_twin.gap import uci as U
from gt_twin.gap import uci_events as E

VERDICT_COLOURS = {"unexplained": "tab:red", "model_form": "tab:gray"}


def _witness_note(ev: dict, row: int) -> str:
    """What AFDP (and GTEP) say within MATCH_ROWS of ``row``."""
    out = []
    for col, w in (ev.get("witness") or {}).items():
        near = [s for s in w["steps"] if abs(s["row"] - row) <= E.MATCH_ROWS]
        if near:
            s = min(near, key=lambda s: abs(s["row"] - row))
            out.append(f"{col} {s['size_mbar']:+.2f} mbar at {s['row']}")
    return "; ".join(out) or "no step"


def _te(w: dict) -> str:
    t = w["timing_error_rows_median"]
    return "none (no match)" if t is None else f"{t:.0f} rows"


def plot_events(res: dict, ev: dict, out: Path) -> dict[str, str]:
    """uci_events.png: daily means of the reference-relative residual per channel, the
    events (colour = verdict), gaps (ticks) and the witness channels' steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = ev["series"]["r"]
    n = r.shape[0]
    w = 24
    k = n // w
    x = (np.arange(k) * w + w / 2)
    wit = ev.get("witness") or {}
    fig, axes = plt.subplots(3 + len(wit), 1, figsize=(13, 2.2 * (3 + len(wit))), sharex=True)
    for j, c in enumerate(U.CHANNELS):
        ax = axes[j]
        m = np.nanmean(r[:k * w, j].reshape(k, w), axis=1)
        ax.plot(x, 100 * m, lw=0.6, color="tab:blue")
        ax.axhline(0, color="k", lw=0.4)
        ax.set_ylabel(f"{c} resid. %")
    for e in ev["events"]:
        col = VERDICT_COLOURS.get(e["verdict"], "tab:green")
        for ax in axes[:3]:
            ax.axvline(e["row"], color=col, lw=1.4 if e["kind"] == "slope" else 0.8, alpha=0.8,
                       ls="--" if e["kind"] == "slope" else ":" if e["excursion"] else "-")
    for g in ev["gaps"]["rows"]:
        axes[0].plot([g, g], [0.9, 1.0], color="k", lw=0.5, transform=axes[0].get_xaxis_transform())
    st = res["series"]["state"]
    for ax, (col, wsc) in zip(axes[3:], wit.items(), strict=True):
        y = st["hidden"].get(col, st["D"].cols[col])
        yc, _ = E.load_corrected(y, st["D"])
        ax.plot(np.arange(yc.size), yc, lw=0.2, color="0.3")
        ax.set_ylabel(f"{col} mbar (load-corr.)")
        for s in wsc["steps"]:
            ax.axvline(s["row"], color="tab:orange", lw=0.6)
        tag = ", withheld from the diagnosis" if wsc["withheld_from_diagnosis"] else ""
        ax.set_title(f"{col}: its own steps (orange){tag}", fontsize=8)
    ys = res["series"]["year"]
    for y in range(int(ys.min()) + 1, int(ys.max()) + 1):
        for ax in axes:
            ax.axvline(int(np.searchsorted(ys, y)), color="k", lw=0.3, ls="--")
    axes[0].set_title("reference-relative residual (daily means); events: green = named effect,"
                      " red = unexplained, grey = model_form, dotted = excursion pair, "
                      "dashed = change of slope; black ticks = gaps", fontsize=8)
    axes[-1].set_xlabel("row (hour above 100 MWh) since 2011-01-01; dashed = new year")
    fig.tight_layout()
    p = out / "uci_events.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    return {"events": str(p)}


def markdown(ev: dict, figs: dict[str, str]) -> str:
    m = ev["method"]
    slopes = [e for e in ev["events"] if e["kind"] == "slope"]
    L = ["## Events in time (reference-relative residual)", "",
         f"Finder: {m['finder']}; minimum segment {m['min_rows']} rows; reference years "
         f"{m['reference_years']}; humidity (AH) a twin input. {len(ev['events']) - len(slopes)} "
         "joint "
         f"change points; verdicts {ev['verdicts']}; {ev['gaps']['count']} gaps in the record. "
         f"Changes of slope ({m['slope_finder']}; minimum segment {m['slope_min_rows']} rows): "
         f"{len(slopes)}, verdicts {ev['slope_verdicts']}.",
         "", f"![events]({Path(figs['events']).name})", "",
         "Sizes: a step in % (TEY in MW); a slope change in % per 1000 rows (TEY in MW per "
         "1000 rows), its best effect as a ramp per 1000 rows.", "",
         "| row | year | approx. date | kind | CDP | TAT | TEY | TEY MW | verdict | best effect"
         " | shrinkage | confidence | gap | excursion | what AFDP / GTEP say |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in ev["events"]:
        b = e["ranking"][0] if e["ranking"] else None
        best = f"{b['effect']} {b['value']:+.2f} {b['unit']}" if b else "-"
        mw = e.get("size_TEY_MW", e.get("size_TEY_MW_per_1000_rows"))
        L.append(f"| {e['row']} | {e['year']} | {e['approx_date']} | {e['kind']} | "
                 + " | ".join(f"{100 * e['size'][c]:+.2f}" for c in U.CHANNELS)
                 + f" | {mw:+.2f} | {e['verdict']} | {best} | "
                 f"{b['shrinkage']:.0%} | {b['confidence']:.2f} | "
                 f"{'yes' if e['at_gap'] else ''} | {'yes' if e['excursion'] else ''} | "
                 f"{_witness_note(ev, e['row'])} |")
    if slopes:
        L += ["", "Changes of slope, per year of rows (slope before -> after ± se of the "
              "change, % per year):", "",
              "| row | approx. date | CDP | TAT | TEY | jump z (CDP, TAT, TEY) | at step event |",
              "|---|---|---|---|---|---|---|"]
        for e in slopes:
            L.append(f"| {e['row']} | {e['approx_date']} | " + " | ".join(
                f"{100 * e['slope_before_per_year'][c]:+.2f} -> "
                f"{100 * e['slope_after_per_year'][c]:+.2f} ± "
                f"{100 * e['slope_change_se_per_year'][c]:.2f}" for c in U.CHANNELS)
                + " | " + ", ".join(f"{e['jump_z'][c]:+.1f}" for c in U.CHANNELS)
                + f" | {'yes' if e['at_step_event'] else ''} |")
    sd = ev.get("slope_detectability_reference")
    if sd:
        L += ["", f"Power of the slope search on this record: a power-meter drift injected at "
              f"{sd['positions']} positions ({sd['window_rows']}-row windows, found within "
              f"{sd['match_rows']} rows): " + ", ".join(
                  f"{x['pct_per_year']:g} %/yr {x['detection_rate']:.0%}" for x in sd["rates"])
              + f"; false positives {sd['false_positive_rate']:.0%}."]
    L += ["", "Longest stable stretches: " + "; ".join(
        f"rows {s['start']['row']}-{s['end']['row']} ({s['rows']} rows, "
        f"{s['start']['approx_date']} to {s['end']['approx_date']})"
        for s in ev["stable_stretches"]), ""]
    for name, w in (ev.get("withheld") or {}).items():
        sl = w.get("slope_changes") or []
        slope_line = [f"{w['column']}'s own changes of slope (same slope search): {len(sl)}" + (
            ": " + "; ".join(f"row {x['row']} ({x['approx_date']}) "
                             f"{x['slope_before_mbar_per_1000_rows']:+.2f} -> "
                             f"{x['slope_after_mbar_per_1000_rows']:+.2f} mbar/1000 rows"
                             for x in sl) if sl else "") + ".", ""]
        L += [f"### Withheld `{name}` ({w['column']}), scored after the diagnosis", "",
              f"{len(w['steps'])} steps of {w['column']} (same finder, operating point "
              f"removed); events named `{w['effect']}`: {w['events_named']}; matched "
              f"{w['matched']}, missed {w['missed']}, named but not explained by "
              f"{w['column']}: {len(w['named_not_explained'])}; median timing error "
              f"{_te(w)}.", "",
              "| row | approx. date | size mbar | at gap | any event within 48 rows | "
              "injected: detected | named | false positives |", "|---|---|---|---|---|---|---|---|"]
        for s in w["steps"]:
            d = s["detectability"]
            L.append(f"| {s['row']} | {s['approx_date']} | {s['size_mbar']:+.2f} | "
                     f"{'yes' if s['at_gap'] else ''} | "
                     f"{'yes' if s['found_any_event_within'] else ''}"
                     f" | {d['detection_rate']:.0%} | {d['named_rate']:.0%} | "
                     f"{d['false_positive_rate']:.0%} |")
        L += [""] + slope_line
    s = ev["step_2013_2014"]
    L += ["### The 2013/2014 step", "",
          "Step of the residual (1000 rows each side): " + ", ".join(
              f"{c} {100 * v:+.2f} %" for c, v in zip(U.CHANNELS, s["fit"]["step"], strict=True))
          + f"; verdict {s['fit']['verdict']}. Data point to: {s['component']}.", "",
          "Recorded evidence (operating point removed): " + ", ".join(
              f"{k} {v['step']:+.3g} (z {v['z']:+.1f})" for k, v in s["evidence"].items()), ""]
    nb = ev["noise_vs_baselines"]["windows"]
    L += ["### Step noise of hourly power (MW): twin + discrepancy vs power given TIT, TAT", "",
          "| window rows | baseline step sd | twin step sd | ratio |", "|---|---|---|---|"]
    for W, v in nb.items():
        L.append(f"| {W} | {v['baseline_power_given_TIT_TAT']['step_sd_MW']:.2f} | "
                 f"{v['twin_plus_discrepancy']['step_sd_MW']:.2f} | "
                 f"{v['ratio_twin_to_baseline']:.2f} |")
    return "\n".join(L) + "\n"


def summary_lines(ev: dict, events: list[dict]) -> list[str]:
    st = [e for e in events if e["kind"] == "step"]
    out = [f"  events: {len(st)} change points, verdicts {ev['verdicts']}, "
           f"{sum(e['at_gap'] for e in st)} at gaps; {len(events) - len(st)} changes of "
           f"slope, verdicts {ev['slope_verdicts']}"]
    for name, w in (ev.get("withheld") or {}).items():
        out.append(f"  withheld {name}: {len(w['steps'])} {w['column']} steps, matched "
                   f"{w['matched']}, missed {w['missed']}, named not explained "
                   f"{len(w['named_not_explained'])}")
    s = ev["step_2013_2014"]
    out.append(f"  2013/2014 step: {s['component']}")
    nb = ev["noise_vs_baselines"]["windows"]
    out.append("  power step noise twin/baseline: " + ", ".join(
        f"{W} rows {v['ratio_twin_to_baseline']:.2f}" for W, v in nb.items()))
    return out
