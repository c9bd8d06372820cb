#!/usr/bin/python3
"""Charts of `fovea bench thesis` (Debian's python3-matplotlib, hence /usr/bin/python3).

Usage: plot_thesis.py [--frames DIR] OUTDIR CSV [CSV ...]

For each CSV (one volume, docs/results/thesis-NAME.csv) writes OUTDIR/thesis-NAME-accuracy.png:
PSNR in the fovea window (solid) and over the whole image (dashed) after each iteration, per
scheme, against the time the image is shown (shown_s: held, then decoded and rendered) at each
link rate, and against cumulative payload bytes (the same at every rate). Then
OUTDIR/thesis-milestones.png: time to the first image and to the full-resolution fovea per scheme,
rate and volume (bars, log scale). With --frames (the directory `fovea bench thesis --frames`
wrote), also OUTDIR/thesis-NAME-iterations.png: each scheme's image after each iteration beside
the truth, as the thesis's Figures 11-14. And OUTDIR/thesis-tables.md: the tables (ours beside
the thesis's, which the CSV carries) in Markdown, for docs/RESULTS.md."""
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

COLOURS = {"region-based": "tab:blue", "coarse-to-fine": "tab:orange",
           "foveal-priority": "tab:green", "fovea-first": "tab:red"}
PSNR_CAP = 60.0  # identical images give +inf; drawn at the cap


def load(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def ordered(values):
    """Distinct values in order of first appearance."""
    seen = []
    for v in values:
        if v not in seen:
            seen.append(v)
    return seen


def psnr(text):
    value = float(text)
    return PSNR_CAP if math.isinf(value) else min(value, PSNR_CAP)


def accuracy_chart(rows, name, out):
    schemes = ordered(r["scheme"] for r in rows)
    rates = ordered(r["rate"] for r in rows)
    fig, axes = plt.subplots(1, len(rates) + 1, figsize=(4.2 * (len(rates) + 1), 4.0),
                             sharey=True, squeeze=False)
    axes = axes[0]
    for col, rate in enumerate(rates + [None]):
        ax = axes[col]
        for scheme in schemes:
            rs = [r for r in rows if r["scheme"] == scheme and r["rate"] == (rate or rates[0])]
            if rate is None:
                x = [int(r["cum_payload_bytes"]) / 1e3 for r in rs]
            else:
                x = [float(r["shown_s"]) for r in rs]
            c = COLOURS.get(scheme)
            ax.plot(x, [psnr(r["psnr_fovea"]) for r in rs], "o-", color=c,
                    label=f"{scheme}, fovea window")
            ax.plot(x, [psnr(r["psnr_image"]) for r in rs], "s--", color=c, alpha=0.6,
                    label=f"{scheme}, whole image")
            for xi, r in zip(x, rs):
                ax.annotate(r["iteration"], (xi, psnr(r["psnr_fovea"])),
                            textcoords="offset points", xytext=(3, 4), fontsize=7)
        if rate is None:
            ax.set_xlabel("cumulative payload (kB), any rate")
            ax.set_title("against bytes", fontsize=9)
        else:
            ax.set_xlabel("time the image is shown (s)")
            ax.set_title(f"link {rate}", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("PSNR against the ray-cast truth (dB)")
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"{name}: accuracy after each iteration (numbers), through the real server and "
                 f"client on emulated links", fontsize=10)
    fig.tight_layout()
    path = os.path.join(out, f"thesis-{name}-accuracy.png")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def milestone_chart(tables, out):
    fig, axes = plt.subplots(1, len(tables), figsize=(6.0 * len(tables), 4.2), squeeze=False)
    axes = axes[0]
    for ax, (name, rows) in zip(axes, tables):
        schemes = ordered(r["scheme"] for r in rows)
        rates = ordered(r["rate"] for r in rows)
        width = 0.8 / (2 * len(schemes))
        for si, scheme in enumerate(schemes):
            for mi, (column, label, hatch) in enumerate(
                    (("first_image_s", "first image", ""),
                     ("full_res_fovea_s", "full-res fovea", "//"))):
                ys = []
                for rate in rates:
                    r = next(r for r in rows if r["scheme"] == scheme and r["rate"] == rate)
                    ys.append(max(float(r[column]), 1e-4))
                xs = [i + (2 * si + mi) * width - 0.4 + width / 2 for i in range(len(rates))]
                ax.bar(xs, ys, width, color=COLOURS.get(scheme), hatch=hatch, alpha=0.85,
                       edgecolor="black", linewidth=0.4, label=f"{scheme}: {label}")
                for x, y in zip(xs, ys):
                    ax.annotate(f"{y:.3g}", (x, y), ha="center", va="bottom", fontsize=6)
        ax.set_xticks(range(len(rates)))
        ax.set_xticklabels(rates)
        ax.set_yscale("log")
        ax.set_ylabel("seconds from the fovea request")
        ax.set_title(name, fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle("Time to the first image and to the full-resolution fovea", fontsize=10)
    fig.tight_layout()
    path = os.path.join(out, "thesis-milestones.png")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def iterations_figure(rows, name, frames, out):
    import matplotlib.image as mpimg

    schemes = ordered(r["scheme"] for r in rows)
    rate = rows[0]["rate"]
    counts = {s: len([r for r in rows if r["scheme"] == s and r["rate"] == rate])
              for s in schemes}
    columns = max(counts.values()) + 1
    fig, axes = plt.subplots(len(schemes), columns, figsize=(2.4 * columns, 2.9 * len(schemes)),
                             squeeze=False)
    for si, scheme in enumerate(schemes):
        rs = [r for r in rows if r["scheme"] == scheme and r["rate"] == rate]
        for c in range(columns):
            ax = axes[si][c]
            ax.axis("off")
            if c == 0:
                path = os.path.join(frames, f"{name}-truth.png")
                title = "truth (ray cast)" if si == 0 else ""
            elif c <= len(rs):
                r = rs[c - 1]
                path = os.path.join(frames, f"{name}-{scheme}-{r['iteration']}.png")
                title = (f"{scheme} {r['iteration']}: {int(r['cum_blocks'])} BLKs\n"
                         f"PSNR {float(r['psnr_fovea']):.1f}/{float(r['psnr_image']):.1f} dB")
            else:
                continue
            if os.path.exists(path):
                ax.imshow(mpimg.imread(path))
            ax.set_title(title, fontsize=7)
    fig.suptitle(f"{name}: the image after each iteration (PSNR fovea window / whole image)",
                 fontsize=9)
    fig.tight_layout()
    path = os.path.join(out, f"thesis-{name}-iterations.png")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def fmt_s(value):
    return "-" if value == "" else f"{float(value):.4f}"


def markdown_tables(tables, out):
    lines = []
    for name, rows in tables:
        schemes = ordered(r["scheme"] for r in rows)
        rates = ordered(r["rate"] for r in rows)
        lines.append(f"### {name}\n")
        head = ["iteration", "scheme", "thesis blocks", "our blocks", "our kB",
                "thesis transmit/render s"] + [f"{rate} transmit/render s" for rate in rates] + [
                "PSNR fovea/whole dB", "SSIM fovea/whole"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        its = ordered(r["iteration"] for r in rows)
        summary = {}
        for it in its + ["all"]:
            for scheme in schemes:
                by_rate = {}
                for rate in rates:
                    rs = [r for r in rows if r["scheme"] == scheme and r["rate"] == rate]
                    by_rate[rate] = rs
                first = by_rate[rates[0]]
                if it == "all":
                    r = first[-1]
                    tb = [x["thesis_blocks"] for x in first]
                    thesis_blocks = str(sum(int(b) for b in tb)) if all(tb) else "-"
                    tt = [x["thesis_transmit_s"] for x in first]
                    tr = [x["thesis_render_s"] for x in first]
                    thesis = (f"{sum(float(t) for t in tt):.4f}/{sum(float(t) for t in tr):.4f}"
                              if all(tt) else "-")
                    ours = [f"{float(rs[-1]['held_s']):.4f}/"
                            f"{sum(float(x['decode_s']) + float(x['render_s']) for x in rs):.4f}"
                            for rs in by_rate.values()]
                    blocks, kb = r["cum_blocks"], int(r["cum_payload_bytes"]) / 1e3
                else:
                    r = next((x for x in first if x["iteration"] == it), None)
                    if r is None:  # schemes differ in their number of iterations
                        continue
                    thesis_blocks = r["thesis_blocks"] or "-"
                    thesis = (f"{fmt_s(r['thesis_transmit_s'])}/{fmt_s(r['thesis_render_s'])}"
                              if r["thesis_blocks"] else "-")
                    ours = []
                    for rs in by_rate.values():
                        x = next(x for x in rs if x["iteration"] == it)
                        ours.append(f"{float(x['transmit_s']):.4f}/"
                                    f"{float(x['decode_s']) + float(x['render_s']):.4f}")
                    blocks, kb = r["blocks"], int(r["payload_bytes"]) / 1e3
                label = "summary" if it == "all" else it
                cells = [label, scheme, thesis_blocks, blocks, f"{kb:.1f}", thesis] + ours + [
                    f"{float(r['psnr_fovea']):.1f}/{float(r['psnr_image']):.1f}",
                    f"{float(r['ssim_fovea']):.3f}/{float(r['ssim_image']):.3f}"]
                lines.append("| " + " | ".join(str(c) for c in cells) + " |")
        lines.append("")
        lines.append("Time to the first image / to the full-resolution fovea (s):\n")
        head = ["scheme", "thesis"] + rates
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for scheme in schemes:
            first = [r for r in rows if r["scheme"] == scheme and r["rate"] == rates[0]]
            thesis = "-"
            if all(x["thesis_transmit_s"] for x in first):
                t1 = float(first[0]["thesis_transmit_s"])
                total = sum(float(x["thesis_transmit_s"]) for x in first)
                thesis = (f"{t1:.4f}/{t1:.4f}" if scheme == "region-based"
                          else f"{t1:.4f}/{total:.4f}")
            cells = [scheme, thesis]
            for rate in rates:
                r = next(r for r in rows if r["scheme"] == scheme and r["rate"] == rate)
                cells.append(f"{float(r['first_image_s']):.4f}/{float(r['full_res_fovea_s']):.4f}")
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    path = os.path.join(out, "thesis-tables.md")
    with open(path, "w") as f:
        f.write("\n".join(lines))
    return path


def main():
    args = sys.argv[1:]
    frames = None
    if len(args) >= 2 and args[0] == "--frames":
        frames, args = args[1], args[2:]
    if len(args) < 2:
        sys.exit(__doc__)
    out = args[0]
    os.makedirs(out, exist_ok=True)
    tables = []
    for path in args[1:]:
        rows = load(path)
        if not rows:
            sys.exit(f"{path}: no rows")
        name = rows[0]["volume"]
        tables.append((name, rows))
        print(accuracy_chart(rows, name, out))
        if frames:
            print(iterations_figure(rows, name, frames, out))
    print(milestone_chart(tables, out))
    print(markdown_tables(tables, out))


if __name__ == "__main__":
    main()
