#!/usr/bin/python3
"""(Debian's python3-matplotlib, hence /usr/bin/python3.) Plots PSNR after each iteration against cumulative render time and bytes, per scheme, from the
CSV `fovea bench render` writes. Usage: plot_render_accuracy.py CSV PNG [TITLE]"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    src, dst = sys.argv[1], sys.argv[2]
    title = sys.argv[3] if len(sys.argv) > 3 else ""
    rows = list(csv.DictReader(open(src)))
    schemes = sorted({r["scheme"] for r in rows}, reverse=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    colours = {"region-based": "tab:blue", "coarse-to-fine": "tab:orange"}
    for scheme in schemes:
        rs = [r for r in rows if r["scheme"] == scheme]
        ms = [float(r["render_ms"]) for r in rs]
        kb = [int(r["bytes"]) / 1024 for r in rs]
        # PSNR is infinite for identical images; cap it for the plot.
        fov = [min(float(r["psnr_fovea"]), 99) for r in rs]
        img = [min(float(r["psnr_image"]), 99) for r in rs]
        c = colours.get(scheme, None)
        for ax, x in ((axes[0], ms), (axes[1], kb)):
            ax.plot(x, fov, "o-", color=c, label=f"{scheme}, fovea window")
            ax.plot(x, img, "s--", color=c, alpha=0.7, label=f"{scheme}, whole image")
            for xi, yi, r in zip(x, fov, rs):
                ax.annotate(r["iteration"], (xi, yi), textcoords="offset points", xytext=(4, 4),
                            fontsize=8)
    axes[0].set_xlabel("cumulative render time (ms)")
    axes[1].set_xlabel("cumulative bytes received (KiB)")
    axes[0].set_ylabel("PSNR against the ray-cast truth (dB)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(dst, dpi=110)


if __name__ == "__main__":
    main()
