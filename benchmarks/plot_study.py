"""Plot error against the number of samples from the study scripts' JSON rows.

Run::

    .venv/bin/python benchmarks/study_paper_table.py --out /tmp/cwb.json
    .venv/bin/python benchmarks/study_lincomb_pca.py --out /tmp/lp.json
    .venv/bin/python benchmarks/plot_study.py /tmp/cwb.json /tmp/lp.json --png docs/images/study.png

Median relative RMS over the four held-out materials, noise-free rows, log-log axes. Drawn
with OpenCV (already a dependency) rather than adding a plotting library.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import cv2
import numpy as np

from core.output.preview import write_png

COLOURS = {  # RGB
    "cwb": (31, 119, 180),
    "pullpush": (255, 127, 14),
    "lincomb": (44, 160, 44),
    "pca": (214, 39, 40),
}
W, H, L, R, T, B = 900, 560, 90, 170, 40, 70


def medians(rows: list[dict]) -> dict[str, list[tuple[int, float]]]:
    groups: dict[tuple[str, int], list[float]] = {}
    for r in rows:
        if r.get("noise", 0.0) == 0.0 and r.get("samples", 0) > 0 and r["method"] in COLOURS:
            groups.setdefault((r["method"], r["samples"]), []).append(r["relative_rms"])
    out: dict[str, list[tuple[int, float]]] = {}
    for (m, n), v in sorted(groups.items()):
        out.setdefault(m, []).append((n, 100 * float(np.median(v))))
    return out


def draw(series: dict[str, list[tuple[int, float]]], *, paper: dict[str, tuple[int, float]]):
    img = np.full((H, W, 3), 255, np.uint8)
    xs = [n for pts in series.values() for n, _ in pts] + [n for n, _ in paper.values()]
    ys = [e for pts in series.values() for _, e in pts] + [e for _, e in paper.values()]
    x0, x1 = np.floor(np.log10(min(xs))), np.ceil(np.log10(max(xs)))
    y0, y1 = np.floor(np.log10(min(ys))), np.ceil(np.log10(max(ys)))

    def px(n: float, e: float) -> tuple[int, int]:
        u = (np.log10(n) - x0) / (x1 - x0)
        v = (np.log10(e) - y0) / (y1 - y0)
        return int(L + u * (W - L - R)), int(H - B - v * (H - T - B))

    font = cv2.FONT_HERSHEY_SIMPLEX
    for d in range(int(x0), int(x1) + 1):
        x, _ = px(10**d, 10**y0)
        cv2.line(img, (x, T), (x, H - B), (225, 225, 225), 1)
        cv2.putText(img, f"1e{d}", (x - 18, H - B + 22), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for d in range(int(y0), int(y1) + 1):
        _, y = px(10**x0, 10**d)
        cv2.line(img, (L, y), (W - R, y), (225, 225, 225), 1)
        cv2.putText(img, f"{10.0**d:g} %", (8, y + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.rectangle(img, (L, T), (W - R, H - B), (0, 0, 0), 1)
    cv2.putText(img, "scalar samples", (W // 2 - 70, H - 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(
        img,
        "median relative RMS, 4 held-out MERL materials",
        (L, 25),
        font,
        0.5,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    for k, (m, pts) in enumerate(series.items()):
        c = COLOURS[m]
        p = [px(n, e) for n, e in pts]
        for a, b in itertools.pairwise(p):
            cv2.line(img, a, b, c, 2, cv2.LINE_AA)
        for q in p:
            cv2.circle(img, q, 4, c, -1, cv2.LINE_AA)
        y = T + 20 + 24 * k
        cv2.line(img, (W - R + 15, y), (W - R + 40, y), c, 2)
        cv2.putText(img, m, (W - R + 48, y + 5), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (label, (n, e)) in enumerate(paper.items()):
        m = label.split()[1]
        q = px(n, e)
        cv2.drawMarker(img, q, COLOURS[m], cv2.MARKER_STAR, 14, 2)
        y = T + 20 + 24 * (len(series) + k)
        cv2.drawMarker(img, (W - R + 27, y), COLOURS[m], cv2.MARKER_STAR, 12, 2)
        cv2.putText(img, label, (W - R + 48, y + 5), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("json", nargs="+", type=Path)
    ap.add_argument("--png", type=Path, required=True)
    args = ap.parse_args()
    rows = [r for f in args.json for r in json.loads(f.read_text())["rows"]]
    paper = {
        "paper cwb": (3 * 69_000, 1.25),
        "paper pullpush": (3 * 69_000, 1.0),
        "paper lincomb": (800, 2.15),
    }
    write_png(args.png, draw(medians(rows), paper=paper))
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
