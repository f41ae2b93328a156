"""The monitor page's drawings, made on the server with the standard library alone: line
plots and the two arms over the sample as SVG, the matrix fill as a PNG (zlib)."""

from __future__ import annotations

import math
import struct
import zlib
from html import escape

_FONT = {'class="title"': 'font-size="13" font-family="sans-serif"',
         'class="tick"': 'font-size="10" font-family="sans-serif"',
         'class="label"': 'font-size="11" font-family="sans-serif"',
         'class="legend"': 'font-size="11" font-family="sans-serif"',
         'class="empty"': 'font-size="14" font-family="sans-serif" fill="#999"'}


def _styled(svg: str) -> str:
    """Font attributes on the text (an SVG shown as an image gets no page CSS, and the CSP
    allows no inline style)."""
    for cls, attrs in _FONT.items():
        svg = svg.replace(cls, f"{cls} {attrs}")
    return svg


def png_rgb(pixels) -> bytes:
    """A PNG of an (H, W, 3) uint8 array (numpy), encoded with zlib."""
    h, w = pixels.shape[:2]
    raw = b"".join(b"\x00" + pixels[y].tobytes() for y in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def _tick_label(t: float, ticks: list[float]) -> str:
    """A tick's label with as many digits as the tick spacing needs."""
    step = abs(ticks[1] - ticks[0]) if len(ticks) > 1 else abs(t) or 1.0
    top = max(abs(x) for x in ticks) or 1.0
    if 1e-3 <= top < 1e5:
        return f"{t:.{max(0, -math.floor(math.log10(step)))}f}"
    return f"{t:.{max(1, math.floor(math.log10(top)) - math.floor(math.log10(step)))}e}"


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo]
    step = 10 ** math.floor(math.log10((hi - lo) / n))
    for m in (1, 2, 5, 10):
        if (hi - lo) / (step * m) <= n:
            step *= m
            break
    start = math.ceil(lo / step) * step
    return [start + i * step for i in range(int((hi - start) / step + 1e-9) + 1)]


PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf")


def svg_plot(series: list[tuple[str, list[tuple[float, float]]]], *, title: str, xlabel: str, ylabel: str,
             width: int = 560, height: int = 300, css_id: str = "", markers: bool = True) -> str:
    """A line plot (series of (label, [(x, y)])) as an SVG string; an empty plot says so."""
    ml, mr, mt, mb = 70, 12, 26, 44
    pw, ph = width - ml - mr, height - mt - mb
    pts = [(x, y) for _, s in series for x, y in s if math.isfinite(x) and math.isfinite(y)]
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" {f"id={chr(34)}{css_id}{chr(34)} " if css_id else ""}'
           f'class="plot" width="{width}" height="{height}" viewBox="0 0 {width} {height}" role="img">',
           f'<rect width="{width}" height="{height}" fill="white"/>',
           f'<text x="{width / 2}" y="16" text-anchor="middle" class="title">{escape(title)}</text>']
    if not pts:
        out.append(f'<text x="{width / 2}" y="{height / 2}" text-anchor="middle" class="empty">nothing yet</text>'
                   '</svg>')
        return _styled("".join(out))
    x0, x1 = min(p[0] for p in pts), max(p[0] for p in pts)
    y0, y1 = min(p[1] for p in pts), max(p[1] for p in pts)
    if x1 - x0 < 1e-12:
        x0, x1 = x0 - 1, x1 + 1
    pad = (y1 - y0) * 0.08 or abs(y1) * 0.05 or 1.0
    y0, y1 = y0 - pad, y1 + pad

    def X(x):
        return ml + (x - x0) / (x1 - x0) * pw

    def Y(y):
        return mt + ph - (y - y0) / (y1 - y0) * ph

    out.append(f'<rect x="{ml}" y="{mt}" width="{pw}" height="{ph}" fill="none" stroke="#888"/>')
    xt, yt = _ticks(x0, x1), _ticks(y0, y1)
    for t in xt:
        out.append(f'<line x1="{X(t):.1f}" y1="{mt + ph}" x2="{X(t):.1f}" y2="{mt + ph + 4}" stroke="#444"/>'
                   f'<text x="{X(t):.1f}" y="{mt + ph + 16}" text-anchor="middle" class="tick">'
                   f'{_tick_label(t, xt)}</text>')
    for t in yt:
        out.append(f'<line x1="{ml - 4}" y1="{Y(t):.1f}" x2="{ml + pw}" y2="{Y(t):.1f}" stroke="#eee"/>'
                   f'<text x="{ml - 6}" y="{Y(t) + 4:.1f}" text-anchor="end" class="tick">{_tick_label(t, yt)}</text>')
    out.append(f'<text x="{ml + pw / 2}" y="{height - 8}" text-anchor="middle" class="label">{escape(xlabel)}</text>'
               f'<text x="14" y="{mt + ph / 2}" text-anchor="middle" class="label" '
               f'transform="rotate(-90 14 {mt + ph / 2})">{escape(ylabel)}</text>')
    for i, (label, s) in enumerate(series):
        s = [(x, y) for x, y in s if math.isfinite(x) and math.isfinite(y)]
        if not s:
            continue
        c = PALETTE[i % len(PALETTE)]
        d = " ".join(f"{X(x):.1f},{Y(y):.1f}" for x, y in s)
        out.append(f'<polyline class="series" fill="none" stroke="{c}" stroke-width="1.5" points="{d}"/>')
        if markers:
            out.extend(f'<circle cx="{X(x):.1f}" cy="{Y(y):.1f}" r="2.5" fill="{c}"/>' for x, y in s)
        ly = mt + 12 + 14 * i
        if label and ly < mt + ph:
            out.append(f'<line x1="{ml + pw - 110}" y1="{ly - 4}" x2="{ml + pw - 94}" y2="{ly - 4}" stroke="{c}" '
                       f'stroke-width="2"/><text x="{ml + pw - 90}" y="{ly}" class="legend">{escape(label)}</text>')
    out.append("</svg>")
    return _styled("".join(out))


def svg_arms(phi_i, theta_i, phi_o, theta_o, joints: dict) -> str:
    """The two arms over the sample, in an oblique view: light (orange) and detector (blue)."""
    w, h, cx, cy, r = 420, 300, 210, 210, 150
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" id="arms-svg" class="plot" width="{w}" height="{h}" '
           f'viewBox="0 0 {w} {h}" role="img"><rect width="{w}" height="{h}" fill="white"/>'
           '<text x="210" y="16" text-anchor="middle" class="title">arms over the sample</text>']

    def proj(theta, phi, rad=r):
        t, p = math.radians(theta), math.radians(phi)
        x, y, z = math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)
        return cx + rad * (x + 0.35 * y), cy - rad * (z * 0.9 + 0.3 * y)

    # the hemisphere's rim (theta = 90) and the sample
    rim = " ".join(f"{proj(90, a)[0]:.1f},{proj(90, a)[1]:.1f}" for a in range(0, 361, 10))
    out.append(f'<polyline points="{rim}" fill="none" stroke="#ccc" stroke-dasharray="4 3"/>')
    disc = " ".join(f"{proj(90, a, 40)[0]:.1f},{proj(90, a, 40)[1]:.1f}" for a in range(0, 361, 15))
    out.append(f'<polygon points="{disc}" fill="#bbb" stroke="#666"/>')
    nx, ny = proj(0, 0, 60)
    out.append(f'<line x1="{cx}" y1="{cy}" x2="{nx:.1f}" y2="{ny:.1f}" stroke="#999" stroke-dasharray="2 2"/>'
               f'<text x="{nx + 4:.1f}" y="{ny:.1f}" class="tick">n</text>')
    for name, th, ph, color in (("light", theta_i, phi_i, "#ff7f0e"), ("detector", theta_o, phi_o, "#1f77b4")):
        if th is None or ph is None:
            continue
        ex, ey = proj(th, ph)
        fx, fy = proj(90, ph, r * math.sin(math.radians(th)))
        out.append(f'<line x1="{cx}" y1="{cy}" x2="{fx:.1f}" y2="{fy:.1f}" stroke="{color}" stroke-opacity="0.35"/>'
                   f'<line x1="{fx:.1f}" y1="{fy:.1f}" x2="{ex:.1f}" y2="{ey:.1f}" stroke="{color}" '
                   f'stroke-opacity="0.35" stroke-dasharray="3 2"/>'
                   f'<line class="arm" x1="{cx}" y1="{cy}" x2="{ex:.1f}" y2="{ey:.1f}" stroke="{color}" '
                   'stroke-width="4"/>'
                   f'<circle cx="{ex:.1f}" cy="{ey:.1f}" r="8" fill="{color}"/>'
                   f'<text x="{ex + (-10 if ex > cx else 10):.1f}" y="{ey - 10:.1f}" class="legend" '
                   f'text-anchor="{"end" if ex > cx else "start"}">{name} θ {th:.1f}° φ {ph:.1f}°</text>')
    y = 36
    for k, v in sorted(joints.items()):
        if isinstance(v, (int, float)):
            out.append(f'<text x="8" y="{y}" class="tick">{escape(k)} {v:.2f}°</text>')
            y += 13
    out.append("</svg>")
    return _styled("".join(out))
