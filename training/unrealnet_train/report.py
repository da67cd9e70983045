"""Markdown report of evaluation results in the paper's layout.

    python -m unrealnet_train.report --results NAME=DIR/results.json [...] \\
        --out docs/results.md [--notes FILE]

One ``NAME=results.json`` per test environment (from
:mod:`unrealnet_train.evaluate`). Writes the RMSE table (rows net, no aug,
oracle, telea, ns, baseline; columns observed, inpaint, both; the best per
column in bold), the ratio net / baseline on "both", the traversability MAE
table (Prob. vs Det., with the paper's values beside), the calibration
table (raw and, with the model's ``sigma_scale``, calibrated σ; per cell
set and feature; single vs fused maps), the invalid-value counts, the
flat-floor lattice artefact, the RMSE per sensor height band and per sensor,
and a verdict per environment against the targets:

1. the net beats every non-learned baseline on every RMSE column;
2. net "both" <= 0.5 x baseline "both" on procedural sets, 0.6 x on real
   scans (a set whose environment is a scan file, not ``procedural:``);
3. net "both" below the oracle's;
4. Prob. MAE below Det. MAE;
5. flat-floor terrain span (1st-99th percentile after removing a plane,
   median over samples) under 2 cm (only where results.json has ``lattice``).

The "Risk" section (only where results.json has ``trav_brier``) has the
pooled Brier score and log loss of Prob. (raw and mapped by the model's
``trav_calibration``) and Det., the declared and false-safe shares at each
risk r (:mod:`unrealnet_train.risk`) and its own targets (Brier of Prob.
below Det.'s, false-safe <= 1.25 r for r = 0.05, 0.1, 0.2), and links the
reliability diagrams: per ``NAME=DIR/X.json`` the first of
``DIR/X_reliability.png`` and ``DIR/reliability.png`` that exists.

Results from an older evaluate, without the newer keys, render without the
tables they lack.

RMSEs are in the features' units (m / rad), each the mean over the seven
features of the per-feature RMSE.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .metrics import FEATURES, SETS, SENSOR_HEIGHT_BANDS
from .risk import FALSE_SAFE_SLACK, FLOOR_BAND_M, FLOOR_RETURNS_MIN, RISK_TARGETS, risk_key, targets

ROWS = [
    ("net", "net (ours)"),
    ("no_aug", "no aug"),
    ("oracle", "oracle"),
    ("telea", "telea"),
    ("telea_unscaled", "telea (OpenCV float, unscaled)"),
    ("ns", "ns"),
    ("baseline", "baseline"),
]
BASELINES = ("oracle", "telea", "telea_unscaled", "ns", "baseline")
PAPER_TRAV = {"det": (0.3000, 0.0546), "prob": (0.2326, 0.0694)}
RATIO_TARGET = 0.6
"""net / baseline target on real scans (issue 14)."""
RATIO_TARGET_PROCEDURAL = 0.5
"""... and on procedural test sets."""


def ratio_target(r: dict) -> float:
    """The net / baseline target of one set's results (by its environment)."""
    return RATIO_TARGET_PROCEDURAL if str(r.get("env", "")).startswith("procedural") else RATIO_TARGET


def _f(x, digits=4) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _pct(x, digits=2) -> str:
    return "n/a" if x is None else f"{100 * x:.{digits}f} %"


def _cm(x) -> str:
    return "n/a" if x is None else f"{100 * x:.2f}"


def _pm(mean, std) -> str:
    return "n/a" if mean is None else f"{mean:.4f} ± {_f(std)}"


def load(specs: list[str]) -> list[tuple[str, dict]]:
    """``NAME=PATH`` strings -> ``[(name, results)]``."""
    out = []
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name or not path:
            raise ValueError(f"--results wants NAME=PATH, got {spec!r}")
        out.append((name, json.loads(Path(path).read_text())))
    return out


def rmse_table(envs: list[tuple[str, dict]]) -> list[str]:
    lines = [
        "| Env | Method | RMSE (observed) | RMSE (inpaint) | RMSE (both) |",
        "|---|---|---|---|---|",
    ]
    for env, r in envs:
        methods = r["methods"]
        best = {}
        for s in SETS:
            vals = [m[s] for m in methods.values() if m.get(s) is not None]
            best[s] = min(vals) if vals else None
        first = True
        for key, label in ROWS:
            if key not in methods:
                continue
            cells = []
            for s in SETS:
                v = methods[key].get(s)
                txt = _f(v)
                # ties at the printed precision are all bold
                cells.append(f"**{txt}**" if v is not None and txt == _f(best[s]) else txt)
            lines.append(f"| {env if first else ''} | {label} | " + " | ".join(cells) + " |")
            first = False
    return lines


def ratio_table(envs: list[tuple[str, dict]]) -> list[str]:
    lines = [
        "| Env | net (both) | baseline (both) | net / baseline | target |",
        "|---|---|---|---|---|",
    ]
    for env, r in envs:
        m = r["methods"]
        net = m.get("net", {}).get("both")
        base = m.get("baseline", {}).get("both")
        ratio = net / base if net is not None and base else None
        lines.append(f"| {env} | {_f(net)} | {_f(base)} | {_f(ratio, 3)} | <= {ratio_target(r)} |")
    return lines


def trav_table(envs: list[tuple[str, dict]]) -> list[str]:
    lines = [
        "| Env | samples | Det. | Prob. (ours) | paper Det. | paper Prob. |",
        "|---|---|---|---|---|---|",
    ]
    pd, pp = PAPER_TRAV["det"], PAPER_TRAV["prob"]
    for env, r in envs:
        if "trav_mae" not in r:
            continue
        mae, std = r["trav_mae"], r.get("trav_mae_std", {})
        det = _pm(mae.get("det"), std.get("det"))
        prob = _pm(mae.get("prob"), std.get("prob"))
        if mae.get("det") is not None and mae.get("prob") is not None:
            if mae["prob"] < mae["det"]:
                prob = f"**{prob}**"
            elif mae["det"] < mae["prob"]:
                det = f"**{det}**"
        lines.append(
            f"| {env} | {r.get('trav_samples', '')} | {det} | {prob} | "
            f"{pd[0]:.4f} ± {pd[1]:.4f} | {pp[0]:.4f} ± {pp[1]:.4f} |"
        )
    return lines


def calibration_tables(envs: list[tuple[str, dict]]) -> list[str]:
    lines = [
        "| Env | cells | cell count | within 1σ | within 2σ | mean z² |",
        "|---|---|---|---|---|---|",
    ]
    ideal = None
    for env, r in envs:
        c = r.get("calibration")
        if not c:
            continue
        ideal = c.get("ideal", ideal)
        for i, s in enumerate(SETS):
            d = c[s]
            lines.append(
                f"| {env if i == 0 else ''} | {s} | {d['cells']} | {_f(d['within_1sigma'], 3)} | "
                f"{_f(d['within_2sigma'], 3)} | {_f(d['mean_z2'], 3)} |"
            )
    if ideal:
        lines.append(
            f"| ideal (Gaussian) | | | {ideal['within_1sigma']:.3f} | "
            f"{ideal['within_2sigma']:.3f} | {ideal['mean_z2']:.3f} |"
        )
    lines += ["", "Per feature, cells with a label (both):", ""]
    lines += [
        "| Env | " + " | ".join(FEATURES) + " |",
        "|---|" + "---|" * len(FEATURES),
    ]
    for env, r in envs:
        c = r.get("calibration")
        if not c:
            continue
        pf = c["both"]["per_feature"]
        cells = [
            f"{_f(pf[f]['within_1sigma'], 2)} / {_f(pf[f]['within_2sigma'], 2)} / "
            f"{_f(pf[f]['mean_z2'], 2)}"
            for f in FEATURES
        ]
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    lines += ["", "(within 1σ / within 2σ / mean z²)"]
    return lines


def height_band_table(envs: list[tuple[str, dict]], cell_set: str = "both") -> list[str]:
    """Terrain / elevation RMSE per height band (results without
    ``height_bands``, from an older evaluate, are left out)."""
    rows = []
    for env, r in envs:
        hb = r.get("height_bands")
        if not hb or "net" not in hb.get("methods", {}):
            continue
        net, base = hb["methods"]["net"][cell_set], hb["methods"].get("baseline", {}).get(cell_set, {})
        total = sum(b["cells"] for b in net.values()) or 1
        first = True
        for band, (lo, hi) in hb["bands"].items():
            n, b = net[band], base.get(band, {})
            if lo is None:
                span = f"< {hi:g}"
            elif hi is None:
                span = f">= {lo:g}"
            else:
                span = f"{lo:g} to {hi:g}"
            share = n["terrain_sse_share"]
            rows.append(
                f"| {env if first else ''} | {band} ({span} m) | {100 * n['cells'] / total:.1f} % | "
                f"{_f(n['terrain'])} / {_f(b.get('terrain'))} | {_f(n['elevation'])} / {_f(b.get('elevation'))} | "
                f"{'n/a' if share is None else f'{100 * share:.1f} %'} |"
            )
            first = False
    if not rows:
        return []
    return [
        "| Env | band (terrain label vs the robot's floor) | cells | terrain RMSE net / baseline (m) "
        "| elevation RMSE net / baseline (m) | share of net's terrain squared error |",
        "|---|---|---|---|---|---|",
    ] + rows


SET_NAMES = {"observed": "observed", "inpaint": "unobserved (inpaint)", "both": "all labelled"}


def sigma_scale_table(envs: list[tuple[str, dict]]) -> list[str]:
    """The σ scales the model's metadata carried (envs without: left out)."""
    rows = [f"| {env} | " + " | ".join(_f(r["sigma_scale"].get(f), 3) if f in r["sigma_scale"] else "1"
                                       for f in FEATURES) + " |"
            for env, r in envs if r.get("sigma_scale")]
    if not rows:
        return []
    return ["| Env | " + " | ".join(FEATURES) + " |", "|---|" + "---|" * len(FEATURES)] + rows


def calibration_feature_table(envs: list[tuple[str, dict]]) -> list[str]:
    """Within 1σ / mean z² per cell set and feature; raw and calibrated rows
    where the model had σ scales."""
    rows = []
    for env, r in envs:
        variants = []
        if r.get("sigma_scale") and r.get("calibration_raw"):
            variants = [("raw", r["calibration_raw"]), ("calibrated", r.get("calibration"))]
        elif r.get("calibration"):
            variants = [("raw", r["calibration"])]
        first = True
        for name, c in variants:
            if not c:
                continue
            for s in SETS:
                if s not in c or "per_feature" not in c[s]:
                    continue
                pf = c[s]["per_feature"]
                cells = [f"{_f(pf[f]['within_1sigma'], 2)} / {_f(pf[f]['mean_z2'], 2)}" for f in FEATURES]
                rows.append(f"| {env if first else ''} | {name} | {SET_NAMES[s]} | " + " | ".join(cells) + " |")
                first = False
    if not rows:
        return []
    return ["| Env | σ | cells | " + " | ".join(FEATURES) + " |",
            "|---|---|---|" + "---|" * len(FEATURES)] + rows + ["", "(within 1σ / mean z²; ideal 0.683 / 1)"]


def fused_table(envs: list[tuple[str, dict]]) -> list[str]:
    """Single vs fused predictions of the same reference samples."""
    rows = []
    for env, r in envs:
        first = True
        for key, name in (("fused_raw", "raw"), ("fused", "calibrated" if r.get("sigma_scale") else "raw")):
            fu = r.get(key)
            if not fu or not fu.get("samples"):
                continue
            sizes = ", ".join(f"{v}×{k}" for k, v in fu.get("group_sizes", {}).items())
            for s in SETS:
                a, b = fu["single"][s], fu["fused"][s]
                ra = fu["rmse"]["single"].get(s)
                rb = fu["rmse"]["fused"].get(s)
                rows.append(
                    f"| {env if first else ''} | {name} | {fu['samples'] if s == 'observed' else ''} "
                    f"{'(' + sizes + ')' if s == 'observed' and sizes else ''} | {SET_NAMES[s]} | "
                    f"{_f(a['within_1sigma'], 3)} / {_f(a['mean_z2'], 2)} | "
                    f"{_f(b['within_1sigma'], 3)} / {_f(b['mean_z2'], 2)} | {_f(ra)} / {_f(rb)} |"
                )
                first = False
    if not rows:
        return []
    return ["| Env | σ | reference samples (groups × size) | cells | single: within 1σ / mean z² "
            "| fused: within 1σ / mean z² | RMSE single / fused |",
            "|---|---|---|---|---|---|---|"] + rows


def invalid_table(envs: list[tuple[str, dict]]) -> list[str]:
    """Counts of impossible predicted values (envs without: left out)."""
    rows = []
    for env, r in envs:
        inv = r.get("invalid_values")
        if not inv:
            continue
        pf = inv["per_feature"]
        cells = []
        for f in FEATURES:
            d = pf[f]
            cells.append(f"{d['range']['count']} / {d['nonfinite_mean']['count']} / {d['bad_stddev']['count']}")
        rows.append(f"| {env} | {inv['cells']} | " + " | ".join(cells)
                    + f" | {inv['any_cell']['count']} ({_pct(inv['any_cell']['share'], 3)}) |")
    if not rows:
        return []
    return ["| Env | grid cells | " + " | ".join(FEATURES) + " | cells with any |",
            "|---|---|" + "---|" * len(FEATURES) + "---|"] + rows + [
        "", "(out of range / non-finite mean / σ <= 0 or non-finite; out of range: step < 0, elevation < "
        "terrain, local_slope and slope outside [0, π/2], local_rough and rough < 0)"]


def lattice_table(envs: list[tuple[str, dict]]) -> list[str]:
    """Flat-floor terrain artefact (envs without ``lattice``: left out)."""
    rows = []
    for env, r in envs:
        lat = r.get("lattice")
        if not lat:
            continue
        st = lat["stats"]
        target = lat.get("target_m", 0.02)
        med = st["span_p1_p99"]["median"]
        span = f"{_cm(med)} / {_cm(st['span_p1_p99']['max'])}"
        if med is not None and med < target:
            span = f"**{span}**"
        share = st["spectral_share"]
        periods = " / ".join(_f(st.get(f"share_period_{p}", {}).get("median"), 2) for p in lat.get("periods", []))
        rows.append(
            f"| {env} | {lat['samples']} ({lat['skipped_samples']}) | {span} | "
            f"{_cm(st['ptp']['median'])} / {_cm(st['ptp']['max'])} | {_cm(st['rms']['median'])} | "
            f"{_f(share['median'], 2)} / {_f(share['max'], 2)} ({_f(lat.get('chance_share'), 2)}) | {periods} | "
            f"{_cm((st.get('band_rms_m') or {}).get('median'))} / {_cm((st.get('band_rms_m') or {}).get('max'))} | "
            f"{_cm(lat['label']['span_p1_p99']['median'])} | {_pct(lat.get('under_target'), 0)} |"
        )
    if not rows:
        return []
    return ["| Env | samples (skipped) | span p1–p99 median / max (cm) | peak-to-peak median / max (cm) "
            "| RMS median (cm) | power at periods 2, 4, 8: median / max (white noise) "
            "| by period 2 / 4 / 8 (median) | RMS at those periods median / max (cm) "
            "| label span median (cm) | samples under 2 cm |",
            "|---|---|---|---|---|---|---|---|---|---|"] + rows


def sensor_tables(envs: list[tuple[str, dict]]) -> list[str]:
    """RMSE of net and baseline per sensor height band and per sensor."""
    rows = []
    for env, r in envs:
        sb = r.get("sensor_breakdown")
        if not sb:
            continue
        first = True
        for kind, d in (("height", sb.get("height_bands", {})), ("sensor", sb.get("sensors", {}))):
            for grp, v in d.get("groups", {}).items():
                ms = v["methods"]
                net, base = ms.get("net", {}), ms.get("baseline", {})
                nb, bb = net.get("both"), base.get("both")
                ratio = nb / bb if nb is not None and bb else None
                label = f"{grp} m" if kind == "height" and grp != "unknown" else grp
                rows.append(
                    f"| {env if first else ''} | {kind}: {label} | {v['samples']} | {_f(net.get('observed'))} | "
                    f"{_f(net.get('inpaint'))} | {_f(nb)} | {_f(bb)} | {_f(ratio, 3)} |"
                )
                first = False
        src = sb.get("height_bands", {}).get("height_source")
        if src and (src.get("label") or src.get("unknown")):
            rows.append(f"| | (heights: {src.get('tensor', 0)} from the shards, {src.get('label', 0)} from "
                        f"the labels, {src.get('unknown', 0)} unknown) | | | | | | |")
    if not rows:
        return []
    return ["| Env | group | samples | net observed | net inpaint | net both | baseline both | net / baseline |",
            "|---|---|---|---|---|---|---|---|"] + rows


def verdict(env: str, r: dict) -> tuple[list[str], list[str]]:
    """Lines of one environment's verdict and the names of missed targets."""
    m = r["methods"]
    if "net" not in m:
        return [f"- {env}: no net results (evaluated without --model)."], [f"{env}: no net"]
    net = m["net"]
    lines, missed = [], []

    def check(ok: bool, name: str, detail: str) -> None:
        lines.append(f"- {'MET' if ok else '**MISSED**'}: {name} ({detail})")
        if not ok:
            missed.append(f"{env}: {name}")

    losses = []
    for b in BASELINES:
        if b not in m:
            continue
        for s in SETS:
            nv, bv = net.get(s), m[b].get(s)
            if nv is None or bv is None:
                continue
            if not nv < bv:
                losses.append(f"{s}: net {nv:.4f} >= {b} {bv:.4f}")
    check(not losses, "net beats every baseline on every metric",
          "; ".join(losses) if losses else "all columns")
    nb, bb, ob = net.get("both"), m.get("baseline", {}).get("both"), m.get("oracle", {}).get("both")
    if nb is not None and bb:
        t = ratio_target(r)
        check(nb <= t * bb, f"net both <= {t} x baseline both",
              f"{nb:.4f} vs {t * bb:.4f}, ratio {nb / bb:.3f}")
    if nb is not None and ob is not None:
        check(nb < ob, "net both below oracle's", f"{nb:.4f} vs {ob:.4f}")
    t = r.get("trav_mae", {})
    if t.get("prob") is not None and t.get("det") is not None:
        check(t["prob"] < t["det"], "Prob. MAE below Det.",
              f"{t['prob']:.4f} vs {t['det']:.4f}")
    lat = r.get("lattice")
    if lat and lat.get("samples"):
        med = lat["stats"]["span_p1_p99"]["median"]
        target = lat.get("target_m", 0.02)
        check(med < target, f"flat-floor terrain span under {100 * target:g} cm",
              f"p1–p99 median {100 * med:.2f} cm, max {100 * lat['stats']['span_p1_p99']['max']:.2f} cm "
              f"over {lat['samples']} samples")
    inv = r.get("invalid_values")
    if inv:
        lines.append(f"- (info) invalid predicted values: {inv['any_cell']['count']} of {inv['cells']} cells")
    if "no_aug" in m and m["no_aug"].get("both") is not None and nb is not None:
        na = m["no_aug"]["both"]
        lines.append(f"- (info) net vs no aug, both: {nb:.4f} vs {na:.4f}")
    return lines, missed


def risk_section(envs: list[tuple[str, dict]], figures: dict[str, str] | None = None) -> list[str]:
    """The "Risk" section: Brier / log loss, declared / false-safe per r,
    the targets, the reliability diagrams ([] without ``trav_brier``)."""
    envs = [(e, r) for e, r in envs if "trav_brier" in r]
    if not envs:
        return []
    cal = any(r.get("trav_calibration") for _, r in envs)
    fitted = next((r["trav_calibration"] for _, r in envs if r.get("trav_calibration")), None)
    out = [
        "",
        "## Risk: can a planner trust \"traversable at risk r\"?",
        "",
        "The traversability MAE's cells (same critical values, ground truth and cells), pooled over the test "
        "set. A planner asking for risk r takes the cells with p >= 1 − r: *declared* is their share of the "
        "valid cells, *false safe* the share of those that are not traversable (a calibrated p has false "
        "safe <= r). Brier = mean (p − gt)²; log loss with p clipped to [1e-6, 1 − 1e-6]. Det. scored as "
        "a probability the same way. "
        + ("*raw*: Prob. as the graph gives it, the paper's product of the features' CDFs; *calibrated*: "
           + ("the features taken as comonotone (p = min_f Φ_f, the upper Fréchet bound), then "
              if fitted.get("dependence") == "comonotone" else "")
           + f"mapped by the model's `trav_calibration` ({len(fitted['x'])} knots, isotonic"
           + (", lowering p only" if fitted.get("lowers_only") else "")
           + f", fitted on {fitted['fitted_on'].split(';')[0]}, {fitted['cells']} cells; never on a test set)."
           if fitted else
           "The model has no `trav_calibration`: Prob. is raw."),
        "",
        "| Env | cells | traversable | Brier Prob. raw | " + ("Brier Prob. calibrated | " if cal else "")
        + "Brier Det. | log loss Prob. raw | " + ("log loss Prob. calibrated | " if cal else "") + "log loss Det. |",
        "|---|---|---|---|" + ("---|" if cal else "") + "---|---|" + ("---|" if cal else "") + "---|",
    ]
    for env, r in envs:
        b, braw, ll, llraw = r["trav_brier"], r["trav_brier_raw"], r["trav_log_loss"], r["trav_log_loss_raw"]
        has = bool(r.get("trav_calibration"))
        row = [env, str(r.get("trav_cells", "")), _f(r.get("trav_traversable_share"), 3), _f(braw["prob"])]
        if cal:
            row.append(_f(b["prob"]) if has else "n/a")
        row += [_f(b["det"]), _f(llraw["prob"], 3)]
        if cal:
            row.append(_f(ll["prob"], 3) if has else "n/a")
        row.append(_f(ll["det"], 3))
        out.append("| " + " | ".join(row) + " |")
    out += ["", "| Env | r | declared raw | false safe raw | " + ("declared calibrated | false safe calibrated | "
                                                                  if cal else "") + "declared Det. | false safe Det. |",
            "|---|---|---|---|" + ("---|---|" if cal else "") + "---|---|"]
    for env, r in envs:
        has = bool(r.get("trav_calibration"))
        for i, k in enumerate(r["risk_raw"]):
            raw, c, d = r["risk_raw"][k], r["risk"][k], r["risk_det"][k]
            row = [env if i == 0 else "", k, _pct(raw["declared"], 1), _fs(raw, float(k))]
            if cal:
                row += [_pct(c["declared"], 1), _fs(c, float(k))] if has else ["n/a", "n/a"]
            row += [_pct(d["declared"], 1), _fs(d, float(k))]
            out.append("| " + " | ".join(row) + " |")
    out += ["", f"False safe in bold where it exceeds {FALSE_SAFE_SLACK} r.", ""]
    what = "calibrated Prob. (what the service gives with the model's map)" if cal else "raw Prob."
    out += [f"Targets, on the {what}: Brier(Prob.) < Brier(Det.); false safe <= {FALSE_SAFE_SLACK} r for r = "
            + ", ".join(risk_key(x) for x in RISK_TARGETS) + ".", ""]
    missed = []
    for env, r in envs:
        t = targets(r)
        parts = ["Brier " + ("n/a" if t["brier"] is None else ("MET" if t["brier"] else "**MISSED**"))]
        for k, ok in t["false_safe"].items():
            parts.append(f"r={k} " + ("n/a (none declared)" if ok is None else ("MET" if ok else "**MISSED**")))
            if ok is False:
                missed.append(f"{env} r={k}")
        if t["brier"] is False:
            missed.append(f"{env} Brier")
        if cal and r.get("trav_calibration"):
            rt = targets({"trav_brier": {"prob": r["trav_brier_raw"]["prob"], "det": r["trav_brier"]["det"]},
                          "risk": r["risk_raw"]})
            raw_missed = (["Brier"] if rt["brier"] is False else []) + [
                f"r={k}" for k, ok in rt["false_safe"].items() if ok is False]
            parts[-1] += " (raw: " + ("all met" if not raw_missed else "missed " + ", ".join(raw_missed)) + ")"
        out.append(f"- {env}: " + ", ".join(parts))
    out += ["", "**Risk targets missed:** " + "; ".join(missed) + "." if missed else "All risk targets met."]
    out += evidence_table(envs)
    if figures:
        out += ["", "Reliability diagrams (per bin of p, 10 equal-width bins: observed traversable share against "
                "mean p; bins under 30 cells not drawn; bars: share of cells per bin):", ""]
        out += [f"![{env} reliability]({figures[env]})" for env, _ in envs if env in figures]
    return out


EVIDENCE_GROUPS = (("cells", "observed", "observed cells"), ("cells", "inferred", "inferred cells"),
                   ("scans", "floor_seen", "scans that saw the floor"),
                   ("scans", "no_floor", "scans that did not"),
                   ("view", "floor_in_view", "floor in the sensor's view"),
                   ("view", "floor_below_view", "floor below its lowest beam"),
                   ("view", "inferred_in_view", "inferred cells in view"),
                   ("view", "inferred_below_view", "inferred cells below the beam"),
                   ("view", "in_view_policy", "costed by the `in_view` policy"))


def evidence_table(envs: list[tuple[str, dict]]) -> list[str]:
    """The targets' scores on the cells with and without input points, on
    the scans that did and did not see the floor and on the cells whose
    floor lay in and below the sensor's field of view (``risk_by_evidence``;
    [] where no set has it)."""
    envs = [(e, r) for e, r in envs if r.get("risk_by_evidence")]
    if not envs:
        return []
    rs = ", ".join(risk_key(x) for x in RISK_TARGETS)
    out = ["", "The same scores on parts of the cells (`risk_by_evidence`; calibrated Prob.): the cells the "
           "input had points in (*observed*) or not (*inferred*), and the cells of the scans that held at least "
           f"{FLOOR_RETURNS_MIN} returns within {FLOOR_BAND_M} m of the floor under the sensor (*saw the floor*) "
           "or not, and the cells whose floor lay in the sensor's field of view or below its lowest beam (the "
           "*blind disc*: no return can come from the floor there, nor from anything on it lower than that "
           "beam; from the sensor's pose, its height and its model's lowest beam, the floor taken level), and "
           "the inferred cells of each (in view: the gaps between rings and the shadows of what the scan did "
           "see), and the cells the service's `in_view` unknown-cell policy costs (observed, or floor in view; "
           "it leaves the others unknown). Both "
           "splits read the floor off the data (the sensor height), which the service does not know.", "",
           f"| Env | cells of | samples | cells | Brier Prob. / Det. | false safe (declared) at r = {rs} |",
           "|---|---|---|---|---|---|"]
    for env, r in envs:
        ev = r["risk_by_evidence"]
        for i, (kind, group, label) in enumerate(EVIDENCE_GROUPS):
            g = (ev.get(kind) or {}).get(group)
            if not g or not g.get("cells"):
                continue
            fs = " / ".join(f"{_fs(g['risk'][risk_key(x)], x)} ({_pct(g['risk'][risk_key(x)]['declared'], 1)})"
                            for x in RISK_TARGETS)
            out.append(f"| {env if i == 0 else ''} | {label} | {g['samples']} | {g['cells']} | "
                       f"{_f(g['brier']['prob'])} / {_f(g['brier']['det'])} | {fs} |")
    return out


def _fs(d: dict, r: float) -> str:
    """A false-safe share, bold above the target."""
    fs = d.get("false_safe")
    if fs is None:
        return "n/a"
    txt = f"{fs:.3f}"
    return f"**{txt}**" if fs > FALSE_SAFE_SLACK * r + 1e-12 else txt


def real_frames_section(rf: dict) -> list[str]:
    """The model on real lidar frames (``python -m unrealnet_train.real_frames``)."""
    out = ["", "## Real lidar frames (Ouster OS1-128, vehicle-mounted, flat street)", "",
           "Terrain against the street's plane fitted to the frame's own ground returns (3.5-12 m); "
           "blind disc: cells nearer than the nearest ground return. Targets: median |error| <= 0.1 m "
           "overall and in the blind disc, 0 invalid values, lattice span < 2 cm.", "",
           "| frame | street (m) | observed cells | median abs err all (m) | blind disc (m) | bias (m) | "
           "median σ (m) | within 1σ | invalid | detrended span (cm) | power at periods 2/4/8 | RMS at those periods (cm) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = list(rf.get("frames", {}).items())
    for name, fr in rows:
        t, b, lat = fr["terrain"]["all"], fr["terrain"].get("blind_disc") or {}, fr.get("lattice") or {}
        out.append(f"| {name} | {fr['street_height_at_sensor_m']:+.2f} | {fr['points_on_grid_cells']} | "
                   f"{t['median_abs_err_m']:.3f} | {_f(b.get('median_abs_err_m'), 3)} | {t['median_bias_m']:+.3f} | "
                   f"{t['median_sigma_m']:.3f} | {_pct(t['within_1_sigma'], 0)} | {sum(fr['invalid'].values())} | "
                   f"{_f(100 * lat['span_p1_p99'] if lat else None, 1)} | {_f(lat.get('spectral_share'), 3)} | "
                   f"{_f(100 * lat['band_rms_m'] if lat.get('band_rms_m') is not None else None, 2)} |")
    if "fused" in rf:
        t = rf["fused"]["terrain"]["all"]
        out.append(f"| fused ({rf['fused']['frames']} frames) | | | {t['median_abs_err_m']:.3f} | "
                   f"{_f((rf['fused']['terrain'].get('blind_disc') or {}).get('median_abs_err_m'), 3)} | "
                   f"{t['median_bias_m']:+.3f} | {t['median_sigma_m']:.3f} | {_pct(t['within_1_sigma'], 0)} | | | | |")
    return out


def render(envs: list[tuple[str, dict]], notes: str | None = None, real_frames: dict | None = None,
           figures: dict[str, str] | None = None) -> str:
    """The report; ``figures`` maps set names to reliability PNG links
    (relative to the report)."""
    out = ["# UNRealNet evaluation results", ""]
    out += ["Generated by `python -m unrealnet_train.report` from:", ""]
    for env, r in envs:
        model = r.get("model", {})
        out.append(
            f"- **{env}**: {r.get('samples')} samples of `{r.get('env')}`"
            + (f", model `{model.get('path')}` (sha256 `{str(model.get('sha256'))[:12]}`)"
               if model else "")
        )
    out += [
        "",
        "## Local mapping accuracy (paper table rmse_results)",
        "",
        "RMSE per feature over all cells of the test set in a cell set, then the mean over "
        "the seven features (terrain, elevation, step, local_rough, rough in m; local_slope, "
        "slope in rad). observed: label valid and an input point in the cell; inpaint: label "
        "valid, no input point; both: label valid. Best per column in bold.",
        "",
    ]
    out += rmse_table(envs)
    if any("telea_unscaled" in r["methods"] for _, r in envs):
        out += [
            "",
            "telea runs `cv2.inpaint` on layers scaled to mm / mrad; *telea (OpenCV float, "
            "unscaled)* runs it on the layers in m / rad, where OpenCV's float Telea adds up to "
            "√2 units per inpainted cell (likely the paper's poor Telea numbers).",
        ]
    out += ["", "## Net / baseline (both)", ""] + ratio_table(envs)
    out += [
        "",
        "## Traversability MAE (paper table prob_trav)",
        "",
        "Per sample a random set of critical values (step U[0.1, 0.4] m, local_slope "
        "U[0.3, 0.9] rad, local_rough U[0.02, 0.08] m, slope U[0.2, 0.6] rad, rough "
        "U[0.03, 0.12] m); ground truth 1 where no label feature exceeds its critical value. "
        "Prob. = Π Φ((c − μ)/σ) (eq. prob_trav2), Det. = Fankhauser/Chilian with equal "
        "weights, both on the net's output; mean ± std over samples of the per-sample MAE.",
        "",
    ]
    out += trav_table(envs)
    out += risk_section(envs, figures)
    out += ["", "## Calibration of the predicted σ", ""] + calibration_tables(envs)
    scales = sigma_scale_table(envs)
    if scales:
        out += ["", "The first table is of the σ scaled by the model's `sigma_scale` "
                "(fitted by `python -m unrealnet_train.calibrate` on a validation split):", ""] + scales
    per_set = calibration_feature_table(envs)
    if per_set:
        out += ["", "### Per cell set and feature", ""] + per_set
    fused = fused_table(envs)
    if fused:
        out += [
            "",
            "### Fused maps",
            "",
            "Each sample with earlier samples of the same environment within 2 m is fused with up to two of "
            "them (the nearest) by the service's per-cell Kalman update with its defaults (`fused_metrics`: "
            "error correlation 0.5, per-feature process noise at 10 Hz, innovation gate 3), on its own grid, "
            "and scored against its labels; *single* is its own prediction. Overlapping predictions with "
            "correlated errors make the fused σ too small (mean z² above single's).",
            "",
        ] + fused
    invalid = invalid_table(envs)
    if invalid:
        out += ["", "## Invalid values in the net's prediction", "",
                "Over every grid cell of every sample, labelled or not.", ""] + invalid
    lattice = lattice_table(envs)
    if lattice:
        out += [
            "",
            "## Lattice artefact on flat floors",
            "",
            "Cells whose label is a flat floor (slope < 0.05 rad, step < 2 cm, rough < 1 cm; the largest "
            "connected region per sample): the net's terrain minus a least-squares plane. Headline: the "
            "1st–99th percentile span (target < 2 cm, bold where the median meets it); peak-to-peak beside it. "
            "Power share: of the residual's 2-D spectrum (zero-filled outside the region), the bins within one "
            "bin of 1/2, 1/4, 1/8 cycles/cell along rows or columns; white noise would give the share in "
            "brackets. The label span is the ground truth's own on the same cells.",
            "",
        ] + lattice
    sensors = sensor_tables(envs)
    if sensors:
        bands = ", ".join(f"{lo:g}–{hi:g}" for _, lo, hi in SENSOR_HEIGHT_BANDS)
        out += [
            "",
            "## Error by sensor height and sensor",
            "",
            f"RMSE (mean over the seven features) per band of the sensor's height above the terrain under it "
            f"({bands} m) and per sensor model.",
            "",
        ] + sensors
    bands = height_band_table(envs)
    if bands:
        out += [
            "",
            "## Where the height error is",
            "",
            "Cells with a label (both) by their label terrain relative to the robot's floor (the median "
            "label terrain of the 1 m x 1 m window under the sensor); not in the paper. Tops of walls and "
            "boxes and the floors of pits or lower levels are often out of the sensor's sight.",
            "",
        ] + bands
    out += ["", "## Verdict", ""]
    all_missed = []
    for env, r in envs:
        lines, missed = verdict(env, r)
        out += [f"### {env}", ""] + lines + [""]
        all_missed += missed
    if all_missed:
        out += ["**Targets missed:** " + "; ".join(all_missed) + "."]
    else:
        out += ["All targets met."]
    if real_frames:
        out += real_frames_section(real_frames)
    if notes:
        out += ["", "## Notes", "", notes.rstrip()]
    return "\n".join(out) + "\n"


def find_reliability_png(results_json: Path) -> Path | None:
    """``DIR/X_reliability.png`` beside ``DIR/X.json``, else ``DIR/reliability.png``."""
    p = Path(results_json).resolve()
    for c in (p.with_name(p.stem + "_reliability.png"), p.parent / "reliability.png"):
        if c.is_file():
            return c
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m unrealnet_train.report", description=__doc__.split("\n")[0])
    ap.add_argument("--results", action="append", required=True, metavar="NAME=PATH",
                    help="an environment's results.json (repeatable)")
    ap.add_argument("--out", required=True, help="markdown file to write")
    ap.add_argument("--notes", help="markdown file appended as Notes (training budget etc.)")
    ap.add_argument("--real-frames", help="real_frames.json of `python -m unrealnet_train.real_frames`")
    a = ap.parse_args(argv)
    envs = load(a.results)
    notes = Path(a.notes).read_text() if a.notes else None
    rf = json.loads(Path(a.real_frames).read_text()) if a.real_frames else None
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figures = {}
    for spec in a.results:
        name, _, path = spec.partition("=")
        png = find_reliability_png(Path(path))
        if png is not None:
            figures[name] = os.path.relpath(png, out.parent.resolve())
    out.write_text(render(envs, notes, rf, figures))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
