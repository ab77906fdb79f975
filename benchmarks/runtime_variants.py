"""Summary of `vfil evaluate` runs of runtime variants: success and achieved-frequency error.

Run: python benchmarks/runtime_variants.py DIR [DIR ...]   (each an evaluate --out directory)
Per directory (variant), method and label: successes, the mean achieved frequency of successful
trials and its error against the label, the same over every trial that wiped (achieved frequency
measured, whatever the success verdict), the worst single-trial error among those, and the
model's closed-loop follower-prediction RMS (θ mrad, ω rad/s, τ N·m) averaged over trials.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def _err(values: list[float], label: float) -> str:
    if not values:
        return "–"
    return f"{np.mean(values):.3f} ({100 * (np.mean(values) / label - 1):+.1f} %)"


def main() -> None:
    """Prints one Markdown table over all directories."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", type=Path)
    args = parser.parse_args()
    print(
        "| variant | method | label Hz | success | achieved, successful | achieved, all wiped "
        "| worst wiped | lead ms | pred. RMS θ mrad / ω / τ |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for d in args.dirs:
        settings = json.loads((d / "settings.json").read_text())
        runtime = settings["sources"].get("runtime", {})
        name = f"{runtime.get('interpolation', '?')}, lead {runtime.get('lead', '?')}"
        if runtime.get("interpolation") != "hold":
            name += f", ω {runtime.get('velocity_reference', 'slope')}"  # slope before it existed
        rows = json.loads((d / "results.json").read_text())
        for method in sorted({r["method"] for r in rows}, reverse=True):
            for label in sorted({r["f_label"] for r in rows}):
                sel = [r for r in rows if r["method"] == method and r["f_label"] == label]
                ok = [r["achieved_frequency_hz"] for r in sel if r["success"]]
                wiped = [r["achieved_frequency_hz"] for r in sel if r["wiped"]]
                worst = max((abs(f / label - 1) for f in wiped), default=None)
                rt = [r.get("runtime") or {} for r in sel]
                leads = sorted({round(1e3 * x["lead_s"], 2) for x in rt if "lead_s" in x})
                pred = [x["follower_prediction_rms"] for x in rt if "follower_prediction_rms" in x]
                p = (
                    "{:.1f} / {:.3f} / {:.3f}".format(
                        1e3 * np.mean([q["theta_rad"] or np.nan for q in pred]),
                        np.mean([q["omega_rad_s"] or np.nan for q in pred]),
                        np.mean([q["tau_nm"] or np.nan for q in pred]),
                    )
                    if pred
                    else "–"
                )
                print(
                    f"| {name} | {method} | {label:g} | {len(ok)}/{len(sel)} | "
                    f"{_err(ok, label)} | {_err(wiped, label)} (n={len(wiped)}) | "
                    f"{'–' if worst is None else f'{100 * worst:.1f} %'} | "
                    f"{', '.join(f'{x:g}' for x in leads) or '–'} | {p} |"
                )


if __name__ == "__main__":
    main()
