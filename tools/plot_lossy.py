#!/usr/bin/python3
"""(Debian's python3-matplotlib, hence /usr/bin/python3.) Plots bytes against rendered-image PSNR
for Fovea's lossy store (one point per stated error E) beside zfp's modes, one panel per preset,
from the CSV tests/bench_lossy writes. Usage: plot_lossy.py CSV PNG [TITLE]"""
import csv
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter  # noqa: E402

# zfp's curves: its own settings (sweeps) and the settings matched to ours, merged per mode.
STYLES = {
    ("fovea", "max-error"): dict(fmt="o-", color="tab:blue", label="fovea --max-error E", lw=2),
    ("zfp", "accuracy"): dict(fmt="s-", color="tab:orange", label="zfp fixed accuracy"),
    ("zfp", "rate"): dict(fmt="^--", color="tab:green", label="zfp fixed rate"),
    ("zfp", "precision"): dict(fmt="v:", color="tab:purple", label="zfp fixed precision"),
}


def main():
    src, dst = sys.argv[1], sys.argv[2]
    title = sys.argv[3] if len(sys.argv) > 3 else (
        "ch2.nii.gz 181x217x181 u8: whole store / whole zfp stream against ray-cast PSNR "
        "(yaw 30, pitch 20, 256x256)")
    rows = list(csv.DictReader(open(src)))
    presets = list(dict.fromkeys(r["preset"] for r in rows))
    ours = [float(r["render_psnr"]) for r in rows if r["codec"] == "fovea"]
    finite = [p for p in ours if math.isfinite(p)]
    # Lossless (identical images, infinite PSNR) is drawn on a line above our finite points; zfp
    # settings finer than that leave the chart through its top.
    top = max(finite) + 10 if finite else 100
    fig, axes = plt.subplots(1, len(presets), figsize=(6.2 * len(presets), 4.8), squeeze=False)
    for ax, preset in zip(axes[0], presets):
        rs = [r for r in rows if r["preset"] == preset]
        for (codec, mode), style in STYLES.items():
            pts = {}
            for r in rs:
                if r["codec"] == codec and r["mode"] == mode:
                    psnr = float(r["render_psnr"])
                    pts[(int(r["bytes"]), r["setting"])] = (psnr, r)
            if not pts:
                continue
            xs = sorted(pts)
            ys = [min(pts[x][0], top) for x in xs]
            ax.plot([x[0] for x in xs], ys, style["fmt"], color=style["color"],
                    label=style["label"], lw=style.get("lw", 1.2), ms=4)
            if codec == "fovea":  # bounds that give the same store share one label
                labels = {}
                for x, y in zip(xs, ys):
                    labels.setdefault((x[0], y), []).append(x[1])
                for (b, y), es in labels.items():
                    es = sorted(es, key=float)
                    ax.annotate("E=" + ",".join(es), (b, y), textcoords="offset points",
                                xytext=(5, 3), fontsize=8, color=style["color"])
        # zfp's lossless (reversible) stream, beside our lossless store.
        for r in rs:
            if r["codec"] == "zfp" and r["mode"] == "reversible":
                ax.plot([int(r["bytes"])], [top], "D", color="tab:red", ms=6,
                        label="zfp reversible (lossless)")
                break
        # The zfp settings matched to each E: hollow rings on their curves.
        for mode, colour in (("accuracy", "tab:orange"), ("rate", "tab:green")):
            m = [r for r in rs if r["codec"] == "zfp" and r["mode"] == mode and r["match_error"]]
            ax.plot([int(r["bytes"]) for r in m], [min(float(r["render_psnr"]), top) for r in m],
                    "o", mfc="none", mec=colour, ms=9, mew=1.2)
        ax.axhline(top, color="grey", lw=0.6, ls=":")
        ax.annotate("lossless", (0.01, top), xycoords=("axes fraction", "data"),
                    textcoords="offset points", xytext=(0, -10), fontsize=8, color="grey")
        ax.set_xscale("log")
        ax.set_ylim(top=top + 3)
        # Fixed rate's sweep runs far past the raw volume; the chart ends soon after the others.
        others = [int(r["bytes"]) for r in rs if r["mode"] != "rate"]
        ax.set_xlim(min(int(r["bytes"]) for r in rs) * 0.8, max(others) * 1.6)
        ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1, 2, 5)))
        ax.xaxis.set_major_formatter(FuncFormatter(lambda b, _: f"{b / 1e6:g} MB"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("compressed bytes (log)")
        ax.set_ylabel(f"rendered-image PSNR, {preset} (dB)")
        ax.set_title(preset, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="lower right")
    fig.suptitle(title + "\nrings: zfp settings matched to each E's rendered PSNR (within 0.1 dB)",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(dst, dpi=110)


if __name__ == "__main__":
    main()
