#!/usr/bin/python3
"""(Debian's python3-matplotlib, hence /usr/bin/python3.) Plots PSNR after each iteration against
cumulative render time and bytes, and the foveal-weighted RMSE against bytes as the step curve a
viewer sees, per scheme (region-based, coarse-to-fine, foveal-priority, fovea-first), from the CSV
`fovea bench render` writes (with --per-node, a row per node: the iteration labels then mark only
where an iteration ends). Usage: plot_render_accuracy.py CSV PNG [TITLE]"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    src, dst = sys.argv[1], sys.argv[2]
    title = sys.argv[3] if len(sys.argv) > 3 else ""
    rows = list(csv.DictReader(open(src)))
    order = ["region-based", "coarse-to-fine", "foveal-priority", "fovea-first"]
    schemes = sorted({r["scheme"] for r in rows}, key=lambda s: order.index(s) if s in order else 9)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.4))
    axes[1].sharey(axes[0])
    colours = {"region-based": "tab:blue", "coarse-to-fine": "tab:orange",
               "foveal-priority": "tab:green", "fovea-first": "tab:red"}
    for scheme in schemes:
        rs = [r for r in rows if r["scheme"] == scheme]
        ms = [float(r["render_ms"]) for r in rs]
        kb = [int(r["bytes"]) / 1024 for r in rs]
        # PSNR is infinite for identical images; cap it for the plot.
        fov = [min(float(r["psnr_fovea"]), 99) for r in rs]
        img = [min(float(r["psnr_image"]), 99) for r in rs]
        c = colours.get(scheme, None)
        # Label each iteration once, at its last row.
        last = [i + 1 == len(rs) or rs[i + 1]["iteration"] != r["iteration"]
                for i, r in enumerate(rs)]
        marker = "o-" if len(rs) < 40 else "-"
        for ax, x in ((axes[0], ms), (axes[1], kb)):
            ax.plot(x, fov, marker, color=c, label=f"{scheme}, fovea window")
            ax.plot(x, img, "--", color=c, alpha=0.7, label=f"{scheme}, whole image")
            for xi, yi, r, end in zip(x, fov, rs, last):
                if end:
                    ax.annotate(r["iteration"], (xi, yi), textcoords="offset points",
                                xytext=(4, 4), fontsize=8)
        # The error a viewer sees after b bytes: that of the last row at or below b.
        rmse = [float(r["foveal_rmse"]) for r in rs]
        axes[2].step(kb, rmse, where="post", color=c, label=scheme)
    axes[0].set_xlabel("cumulative render time (ms)")
    axes[1].set_xlabel("cumulative bytes received (KiB)")
    axes[0].set_ylabel("PSNR against the ray-cast truth (dB)")
    axes[2].set_xlabel("cumulative bytes received (KiB)")
    axes[2].set_ylabel("foveal-weighted RMSE (lower is better)")
    axes[2].set_xscale("symlog", linthresh=1)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=7, loc="lower right")
    axes[2].legend(fontsize=8, loc="lower left")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(dst, dpi=110)


if __name__ == "__main__":
    main()
