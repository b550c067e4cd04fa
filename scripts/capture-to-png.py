#!/usr/bin/env python3
"""Render a terminal capture (`tmux capture-pane -p > FILE.txt`) as a PNG, for docs/img/.

Usage: capture-to-png.py CAPTURE.txt OUT.png
Needs Pillow (`pip install pillow`) and a monospace TTF (DejaVu Sans Mono, Debian's
fonts-dejavu-core; override with FONT=/path/to/font.ttf). Light text on a dark background, one
character cell per character, no colours (the capture is plain text).
"""

import os
import sys

from PIL import Image, ImageDraw, ImageFont

FONT = os.environ.get("FONT", "/usr/share/fonts/truetype/dejavu/DejaVuSansMono.ttf")
SIZE = 14


def main() -> None:
    src, out = sys.argv[1], sys.argv[2]
    with open(src, encoding="utf-8") as f:
        lines = [line.rstrip("\n") for line in f]
    while lines and not lines[-1].strip():
        lines.pop()
    font = ImageFont.truetype(FONT, SIZE)
    left, top, right, bottom = font.getbbox("M")
    cell_w = font.getlength("M")
    cell_h = int((bottom - top) * 1.45) + 1
    cols = max((len(line) for line in lines), default=1)
    pad = 12
    img = Image.new(
        "RGB",
        (int(cols * cell_w) + 2 * pad, len(lines) * cell_h + 2 * pad),
        (24, 26, 33),
    )
    draw = ImageDraw.Draw(img)
    for i, line in enumerate(lines):
        draw.text((pad, pad + i * cell_h), line, font=font, fill=(220, 223, 228))
    img.save(out)


if __name__ == "__main__":
    main()
