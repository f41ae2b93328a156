"""acquisition.monitor.drawing: the PNG written with zlib alone decodes to its pixels; the line
plots and the arms are well-formed SVG that show what they were given (series, markers, the
arms where their angles put them, the joints), escape their text and style it without CSS."""

from __future__ import annotations

import math
import struct
import xml.etree.ElementTree as ET
import zlib

import numpy as np
import pytest

from acquisition.monitor.drawing import PALETTE, _ticks, png_rgb, svg_arms, svg_plot

SVG = "{http://www.w3.org/2000/svg}"


def chunks(png: bytes) -> list[tuple[bytes, bytes]]:
    """(kind, data) of every chunk, each one's CRC checked."""
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    out, pos = [], 8
    while pos < len(png):
        (n,) = struct.unpack(">I", png[pos:pos + 4])
        kind, data = png[pos + 4:pos + 8], png[pos + 8:pos + 8 + n]
        (crc,) = struct.unpack(">I", png[pos + 8 + n:pos + 12 + n])
        assert crc == zlib.crc32(kind + data) & 0xFFFFFFFF, kind
        out.append((kind, data))
        pos += 12 + n
    return out


def elements(svg: str, tag: str) -> list[ET.Element]:
    return ET.fromstring(svg).findall(f".//{SVG}{tag}")


def test_the_png_decodes_to_exactly_its_pixels():
    pixels = np.random.default_rng(5).integers(0, 256, (3, 7, 3), dtype=np.uint8)
    found = chunks(png_rgb(pixels))
    assert [k for k, _ in found] == [b"IHDR", b"IDAT", b"IEND"]
    w, h, depth, colour, compression, filtering, interlace = struct.unpack(">IIBBBBB", found[0][1])
    assert (w, h, depth, colour, compression, filtering, interlace) == (7, 3, 8, 2, 0, 0, 0)  # 8-bit RGB
    raw = zlib.decompress(found[1][1])
    rows = [raw[y * (1 + 7 * 3):(y + 1) * (1 + 7 * 3)] for y in range(3)]
    assert all(r[0] == 0 for r in rows)  # filter type None: the bytes are the pixels
    decoded = np.frombuffer(b"".join(r[1:] for r in rows), dtype=np.uint8).reshape(3, 7, 3)
    np.testing.assert_array_equal(decoded, pixels)


def test_an_empty_plot_says_so():
    for series in ([], [("a", [])], [("a", [(math.nan, 1.0), (1.0, math.inf)])]):
        svg = svg_plot(series, title="t", xlabel="x", ylabel="y")
        texts = [e.text for e in elements(svg, "text")]
        assert "nothing yet" in texts and not elements(svg, "polyline")


def test_a_plot_draws_each_series_with_its_finite_points_inside_the_frame():
    a = [(0.0, 1.0), (1.0, 2.0), (2.0, math.nan), (3.0, 0.5)]
    b = [(0.5, 1.5), (2.5, 1.0)]
    svg = svg_plot([("a", a), ("b", b), ("empty", [])], title="t", xlabel="x", ylabel="y", width=400, height=200)
    root = ET.fromstring(svg)
    assert (root.get("width"), root.get("height"), root.get("viewBox")) == ("400", "200", "0 0 400 200")
    lines = elements(svg, "polyline")
    assert [p.get("stroke") for p in lines] == [PALETTE[0], PALETTE[1]]  # the empty series draws nothing
    points = [[tuple(map(float, xy.split(","))) for xy in p.get("points").split()] for p in lines]
    assert [len(p) for p in points] == [3, 2]  # the NaN point left out
    frame = next(r for r in elements(svg, "rect") if r.get("fill") == "none")
    x0, y0 = float(frame.get("x")), float(frame.get("y"))
    x1, y1 = x0 + float(frame.get("width")), y0 + float(frame.get("height"))
    for x, y in (xy for p in points for xy in p):
        assert x0 <= x <= x1 and y0 <= y <= y1
    # the x extremes of the data are the frame's edges; larger y is higher up
    xs = [x for p in points for x, _ in p]
    assert min(xs) == pytest.approx(x0, abs=0.05) and max(xs) == pytest.approx(x1, abs=0.05)
    (ax, ay), (bx, by) = points[0][0], points[0][1]
    assert by < ay and bx > ax
    assert len(elements(svg, "circle")) == 5  # a marker per finite point
    assert not elements(svg_plot([("a", a)], title="t", xlabel="x", ylabel="y", markers=False), "circle")
    legend = [e.text for e in elements(svg, "text") if e.get("class") == "legend"]
    assert legend == ["a", "b"]


def test_a_flat_or_single_x_series_still_draws():
    for s in ([(1.0, 2.0), (2.0, 2.0)], [(1.0, 2.0), (1.0, 3.0)], [(0.0, 0.0)]):
        svg = svg_plot([("s", s)], title="t", xlabel="x", ylabel="y")
        (line,) = elements(svg, "polyline")
        assert all(math.isfinite(float(v)) for xy in line.get("points").split() for v in xy.split(","))


def test_text_is_escaped_and_styled_without_css():
    svg = svg_plot([("<b>&", [(0, 1), (1, 2)])], title='a "title" <script>', xlabel="x & y", ylabel="<y>",
                   css_id="slices-svg")
    assert "<script>" not in svg and "<b>" not in svg
    texts = {e.text for e in elements(svg, "text")}
    assert {'a "title" <script>', "x & y", "<y>", "<b>&"} <= texts  # as given, once parsed
    assert ET.fromstring(svg).get("id") == "slices-svg"
    for e in elements(svg, "text"):  # an SVG shown as an <img> gets no page CSS
        assert e.get("font-family") == "sans-serif" and e.get("font-size"), e.get("class")


@pytest.mark.parametrize("lo, hi", [(0.0, 1.0), (-0.08, 1.08), (0.0, 1e-6), (-300.0, 12.0), (2.5, 2.75), (1e5, 3e5)])
def test_ticks_are_round_steps_inside_the_range(lo, hi):
    t = _ticks(lo, hi)
    step = t[1] - t[0]
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-9
    assert 2 <= len(t) <= 6 and np.allclose(np.diff(t), step)
    assert lo - 1e-9 * abs(step) <= t[0] < lo + step and hi - step < t[-1] <= hi + 1e-9 * abs(step)


def test_ticks_of_an_empty_or_non_finite_range_are_its_start():
    assert _ticks(3.0, 3.0) == [3.0] and _ticks(2.0, 1.0) == [2.0]
    (start,) = _ticks(math.nan, 1.0)
    assert math.isnan(start)
    assert len(_ticks(0.0, math.inf)) == 1


def arm_ends(svg: str) -> dict[str, tuple[float, float, float, float]]:
    lines = [e for e in elements(svg, "line") if e.get("class") == "arm"]
    colours = {"#ff7f0e": "light", "#1f77b4": "detector"}
    return {colours[e.get("stroke")]: tuple(float(e.get(k)) for k in ("x1", "y1", "x2", "y2")) for e in lines}


def test_the_arms_point_where_their_angles_put_them():
    ends = arm_ends(svg_arms(0.0, 0.0, 180.0, 30.0, {}))
    (lx0, ly0, lx, ly), (dx0, dy0, dx, dy) = ends["light"], ends["detector"]
    assert (lx0, ly0) == (dx0, dy0)  # both from the sample's centre
    assert lx == pytest.approx(lx0) and ly < ly0  # θ = 0: straight up
    assert dx < lx0 and ly < dy < dy0  # φ = 180°: to the left; θ = 30°: lower than the pole
    # opposite azimuths, same zenith: mirror images about the vertical through the centre
    ends = arm_ends(svg_arms(0.0, 40.0, 180.0, 40.0, {}))
    (cx, _, lx, ly), (_, _, dx, dy) = ends["light"], ends["detector"]
    assert lx - cx == pytest.approx(cx - dx, abs=0.11) and ly == pytest.approx(dy, abs=0.11)
    # the larger the zenith, the lower the arm's end
    heights = [arm_ends(svg_arms(0.0, t, None, None, {}))["light"][3] for t in (0.0, 30.0, 60.0, 89.0)]
    assert heights == sorted(heights)


def test_an_arm_without_angles_is_not_drawn_and_the_joints_are_listed():
    svg = svg_arms(None, None, 90.0, 45.0, {"detector_zenith": -45.0, "light_zenith": 12.345, "<x>": 1, "state": "moving"})
    assert set(arm_ends(svg)) == {"detector"}
    texts = [e.text for e in elements(svg, "text") if e.get("class") == "tick"]
    assert ["<x> 1.00°", "detector_zenith -45.00°", "light_zenith 12.35°"] == [t for t in texts if "°" in t]
    assert not any("moving" in t for t in texts)  # only numbers are joints
    assert any("detector θ 45.0° φ 90.0°" == e.text for e in elements(svg, "text"))
