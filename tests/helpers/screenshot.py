"""A terminal capture (``tmux capture-pane -p -e``: text with ANSI colours) rendered to a PNG.

The colours are parsed by rich (``Text.from_ansi``), the text drawn by Pillow in the
DejaVu Sans Mono that matplotlib ships (so no system font is needed).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
from PIL import Image, ImageDraw, ImageFont
from rich.color import Color
from rich.style import Style
from rich.text import Text

FONTS = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
BACKGROUND = (24, 24, 24)
FOREGROUND = (220, 220, 220)


def _rgb(color: Color | None, default):
    if color is None or color.is_default:
        return default
    triplet = color.get_truecolor()
    return (triplet.red, triplet.green, triplet.blue)


def render_png(capture: str, path: Path, font_size: int = 14) -> Path:
    """Draw the captured screen (one line per row) into ``path``; returns it."""
    font = ImageFont.truetype(str(FONTS / "DejaVuSansMono.ttf"), font_size)
    bold = ImageFont.truetype(str(FONTS / "DejaVuSansMono-Bold.ttf"), font_size)
    cell_w = round(font.getlength("M"))
    cell_h = round(font_size * 1.3)
    lines = capture.rstrip("\n").split("\n")
    texts = [Text.from_ansi(line) for line in lines]
    width = max((len(t.plain) for t in texts), default=1) or 1
    image = Image.new("RGB", (cell_w * width + 16, cell_h * len(lines) + 16), BACKGROUND)
    draw = ImageDraw.Draw(image)
    for row, text in enumerate(texts):
        y = 8 + row * cell_h
        for span_start, span_end, style in _spans(text):
            segment = text.plain[span_start:span_end]
            x = 8 + span_start * cell_w
            fg = _rgb(style.color if style else None, FOREGROUND)
            bg = _rgb(style.bgcolor if style else None, None)
            if bg is not None:
                draw.rectangle([x, y, x + cell_w * len(segment), y + cell_h], fill=bg)
            draw.text((x, y), segment, font=bold if style and style.bold else font, fill=fg)
    path.parent.mkdir(parents=True, exist_ok=True)
    image.save(path)
    return path


def _spans(text: Text):
    """(start, end, style) covering the whole line, the unstyled parts with style None."""
    cuts = sorted({0, len(text.plain), *[s.start for s in text.spans], *[s.end for s in text.spans]})
    for start, end in zip(cuts, cuts[1:]):
        styles = [s.style for s in text.spans if s.start <= start and s.end >= end]
        style = None
        for s in styles:
            style = s if style is None else style + s
        if isinstance(style, str):
            style = Style.parse(style)
        yield start, end, style
