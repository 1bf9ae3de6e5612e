"""Render resources/icons/brdflab.svg to a PNG (the desktop entry's icon), with QtSvg, offscreen.

python packaging/render_icon.py [OUT.png] [SIZE]
"""

import os
import sys
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

from PySide6.QtCore import Qt
from PySide6.QtGui import QGuiApplication, QImage, QPainter
from PySide6.QtSvg import QSvgRenderer

ROOT = Path(__file__).resolve().parents[1]
SVG = ROOT / "resources" / "icons" / "brdflab.svg"


def render(out: Path, size: int = 256) -> None:
    app = QGuiApplication.instance() or QGuiApplication([])  # noqa: F841  (fonts need one)
    renderer = QSvgRenderer(str(SVG))
    if not renderer.isValid():
        raise SystemExit(f"{SVG}: not a valid SVG")
    image = QImage(size, size, QImage.Format.Format_ARGB32)
    image.fill(Qt.GlobalColor.transparent)
    painter = QPainter(image)
    renderer.render(painter)
    painter.end()
    if not image.save(str(out)):
        raise SystemExit(f"{out}: could not write the PNG")


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("brdflab.png")
    render(target, int(sys.argv[2]) if len(sys.argv) > 2 else 256)
    print(target)
