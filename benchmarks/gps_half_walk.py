"""Half-walk test of the GPS self-calibration (issue 17; not part of the test suite).

Usage, from the repository root::

    python benchmarks/gps_half_walk.py [CORPUS_DIR] [--update-doc docs/accuracy.md]

For every dev recording with a GPS walk, the steps are split at the middle of the walking time
(halfway between the first and the last step).  The gain is fitted
(:func:`pdrkit.gps_calibration.fit_gps_gain`) on the steps and GPS fixes of the first half only;
the second half's distance is predicted as that gain times the default model's lengths of the
second half's steps (the default model alone when the first half's fit is not trusted, as
``pdrkit run`` would do), and compared with the second half's GPS path length
(:func:`pdrkit.gps_calibration.gps_path_length` over the screened fixes, from the split to the
last step; defined in ``docs/metrics.md``).  Prints a Markdown table; ``--update-doc`` puts it in
the ``gps-half-walk`` block of the given file.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

import pdrkit
from pdrkit.evaluation import update_doc_block
from pdrkit.gps_calibration import fit_walker_gain, gps_path_length, screen_fixes
from pdrkit.heading import estimate_heading, heading_streams
from pdrkit.step_length import step_lengths
from pdrkit.steps import detect_steps, detect_steps_linear

#: The issue's GPS walks: seed fieldwalk3, the neva-y walks, the Tclack88 GPS walks, sannatikk.
WALKS = (
    "seed/fieldwalk3.mat",
    "matlab-mobile/neva-y/oldeng2.mat",
    "matlab-mobile/neva-y/oldengwalk.mat",
    "matlab-mobile/neva-y/southlawnwalk.mat",
    "matlab-mobile/neva-y/kitchenwalk.mat",
    "matlab-mobile/tclack88-orientation/130_hand_mag_gps.mat",
    "phyphox/tclack88-45steps",
    "phyphox/tclack88-157steps",
    "phyphox/sannatikk-walk",
)
#: Reported beside the walks, not in their median: a run.
OTHERS = ("matlab-mobile/neva-y/oldengrun.mat",)


def _steps(rec):
    if rec.accelerometer is not None:
        return detect_steps(rec.accelerometer.t_s, rec.accelerometer.values)
    lin = rec.get("linear_acceleration")
    return detect_steps_linear(lin.t_s, lin.values)


def half_walk(path) -> dict:
    """One recording's half-walk row, and the whole walk's calibration for comparison."""
    rec = pdrkit.read(path)
    st = _steps(rec)
    L = step_lengths(st)
    row = {"steps": st.count, "gps_fixes": 0 if rec.gps is None else len(rec.gps)}
    fixes = screen_fixes(rec.gps) if rec.gps is not None else None
    if st.count < 4 or fixes is None or len(fixes) < 2:
        return {**row, "note": "no steps or no usable GPS"}
    t0, t1 = float(st.t_s[0]), float(st.t_s[-1])
    mid = 0.5 * (t0 + t1)
    t_end = min(t1, float(fixes.t_s[-1]))  # the reference needs fixes up to its end
    # The steps' headings, as pdrkit run gives them to the fit (displacements first, then paths).
    heading = estimate_heading(rec).at(st.t_s) if any(x is not None for x in heading_streams(rec)) else None
    cal = fit_walker_gain(st.t_s, L, rec.gps, step_heading_rad=heading, t_range_s=(-np.inf, mid))
    second = (st.t_s > mid) & (st.t_s <= t_end)
    default_m = float(np.sum(L[second]))
    ref_m, acc = gps_path_length(fixes, mid, t_end) if t_end > mid else (float("nan"), float("nan"))
    gain = cal.gain if cal.trusted else 1.0
    pred = gain * default_m
    full = fit_walker_gain(st.t_s, L, rec.gps, step_heading_rad=heading)
    a = max(t0, float(fixes.t_s[0]))
    inside = (st.t_s > a) & (st.t_s <= t_end)
    full_ref, _ = gps_path_length(fixes, a, t_end) if t_end > a else (float("nan"), float("nan"))
    full_gain = full.gain if full.trusted else 1.0
    row.update(split_s=mid, gain=cal.gain, gain_sd=cal.gain_sd, trusted=cal.trusted, measure=cal.measure, stretches=cal.n_stretches,
               reason=cal.reason, second_default_m=default_m, second_pred_m=pred, second_gps_m=ref_m,
               default_err_pct=100 * (default_m - ref_m) / ref_m, pred_err_pct=100 * (pred - ref_m) / ref_m,
               accuracy_m=acc, full_gain=full.gain, full_gain_sd=full.gain_sd, full_trusted=full.trusted, full_measure=full.measure,
               full_gps_m=full_ref, full_default_m=float(np.sum(L[inside])),
               full_pred_m=full_gain * float(np.sum(L[inside])), full_total_m=full_gain * float(np.sum(L)))
    return row


def _markdown(rows: dict, command: str) -> str:
    lines = [
        "## GPS self-calibration: half-walk test",
        "",
        f"`{command}`. Gain fitted on the first half's steps and GPS (20 s walking stretches; displacements, "
        "else path lengths, as `pdrkit run` does; generalised least squares with the errors propagated from the "
        "fixes' stated accuracy, `docs/metrics.md`), second half "
        "predicted; reference: the second half's GPS path length (`docs/metrics.md`). A first half whose fit is "
        "not trusted predicts with the default model (as `pdrkit run` would).",
        "",
        "| recording | steps | first-half gain | trusted | 2nd half GPS m | default m (error %) | calibrated m (error %) |",
        "|---|---|---|---|---|---|---|",
    ]
    errs, errs_default = [], []
    for rel, r in rows.items():
        if "gain" not in r:
            lines.append(f"| {rel} | {r['steps']} | - | - | - | {r.get('note', '')} | - |")
            continue
        gain = "-" if not np.isfinite(r["gain"]) else f"{r['gain']:.3f} +- {r['gain_sd']:.3f}"
        trusted = f"yes ({r['measure']})" if r["trusted"] else f"no: {r['reason']}"
        lines.append(f"| {rel} | {r['steps']} | {gain} | {trusted} | {r['second_gps_m']:.1f} | "
                     f"{r['second_default_m']:.1f} ({r['default_err_pct']:+.1f}) | {r['second_pred_m']:.1f} "
                     f"({r['pred_err_pct']:+.1f}) |")
        if rel in WALKS and np.isfinite(r["pred_err_pct"]):
            errs.append(abs(r["pred_err_pct"]))
            errs_default.append(abs(r["default_err_pct"]))
    lines += ["", "The whole walk (what `pdrkit run` does): gain fitted on all of it (displacements along the fused "
              "heading, path lengths where those give no trusted gain); distance over the span with GPS "
              "fixes against the GPS path length over that span.", "",
              "| recording | gain | trusted | GPS path m | default m (error %) | pdrkit run m (error %) |",
              "|---|---|---|---|---|---|"]
    for rel, r in rows.items():
        if "full_gain" not in r:
            continue
        gain = "-" if not np.isfinite(r["full_gain"]) else f"{r['full_gain']:.3f} +- {r['full_gain_sd']:.3f}"
        ref = r["full_gps_m"]
        lines.append(f"| {rel} | {gain} | {'yes (' + r['full_measure'] + ')' if r['full_trusted'] else 'no'} | {ref:.1f} | "
                     f"{r['full_default_m']:.1f} ({100 * (r['full_default_m'] - ref) / ref:+.1f}) | "
                     f"{r['full_pred_m']:.1f} ({100 * (r['full_pred_m'] - ref) / ref:+.1f}) |")
    if errs:
        n_trusted = sum(1 for rel, r in rows.items() if rel in WALKS and r.get("trusted"))
        lines += ["", f"Walks ({len(errs)}; the run `oldengrun` not included; {n_trusted} first halves trusted): median absolute error "
                  f"{np.median(errs):.1f} % calibrated (worst {np.max(errs):.1f} %), {np.median(errs_default):.1f} % "
                  f"default (worst {np.max(errs_default):.1f} %)."]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", default=os.environ.get("PDRKIT_CORPUS", "../shared/data"))
    ap.add_argument("--update-doc", help="markdown file whose gps-half-walk block to replace")
    args = ap.parse_args(argv)
    rows = {}
    for rel in WALKS + OTHERS:
        p = Path(args.corpus) / rel
        if not p.exists():
            print(f"{p}: not found", file=sys.stderr)
            continue
        rows[rel] = half_walk(p)
    text = _markdown(rows, "python benchmarks/gps_half_walk.py")
    print(text)
    if args.update_doc:
        update_doc_block(args.update_doc, "gps-half-walk", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
