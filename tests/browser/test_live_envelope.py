"""Issue 15: a 10-minute pass at 4 ms (150,000 samples) is drawn whole in the Live view at display rate: past
``drawLimit`` samples the whole-pass plots draw the pass's envelope (frontend/js/plots.js Envelope: each channel's
extremes per bucket, at most 4096 buckets), which keeps every minimum, maximum and gap; a strip chart the full-rate
buffers cover draws the samples. In the real console page (its own module, Debian's Chromium)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from .conftest import open_view

pytestmark = pytest.mark.browser

N = 150_000
T = 0.004

# 150,000 samples of a 4 ms pass: a sine on r and y, a one-sample spike on y at tick 77,777, a one-sample gap on
# u at tick 100,000, d constant
SAMPLES = """(n, T) => {
  const rows = [];
  for (let k = 0; k < n; k++) {
    const t = k * T, r = 5 + 5 * Math.sin(2 * Math.PI * 0.14 * t);
    rows.push({ t, r, y: k === 77777 ? 60 : r + 0.1 * Math.sin(k), psi: r, e: 0.1 * Math.sin(k),
                u: k === 100000 ? null : 2 + Math.cos(2 * Math.PI * 0.14 * t), d: 0.5 });
  }
  return rows;
}"""


def test_the_envelope_keeps_every_extreme_at_a_bounded_size(page, console):
    open_view(page, console, "live")
    got = page.evaluate("""async ([n, T]) => {
        const { Envelope } = await import("/js/plots.js");
        const rows = (%s)(n, T);
        const env = new Envelope(["t", "r", "y", "psi", "e", "u", "d"], 4096);
        for (const row of rows) env.push(row);
        const c = env.columns();
        let gap = 0; for (const v of c.u) if (v === null) gap++;
        return { size: env.size, count: env.count, t: c.t, y: c.y, r: c.r, gap,
                 ymax: Math.max(...c.y), rmin: Math.min(...c.r), rmax: Math.max(...c.r) };
    }""" % SAMPLES, [N, T])
    assert got["count"] == N and got["size"] == 64  # 150,000 / 64 = 2,344 buckets <= 4096
    assert len(got["t"]) == 2 * -(-N // 64)
    t = np.asarray(got["t"])
    assert t[0] == 0.0 and t[-1] == pytest.approx((N - 1) * T) and np.all(np.diff(t) >= 0)
    assert got["ymax"] == 60.0  # the one-sample spike
    i = int(np.argmax(got["y"]))
    assert t[i - 1 if i % 2 else i] <= 77_777 * T <= t[i if i % 2 else i + 1]  # in its own bucket
    k = np.arange(N) * T
    r = 5 + 5 * np.sin(2 * np.pi * 0.14 * k)
    assert_allclose([got["rmin"], got["rmax"]], [r.min(), r.max()], rtol=0, atol=1e-12)  # the extremes themselves
    assert got["gap"] == 0  # a gap of one sample in a bucket of 64 keeps the bucket's values (no null bucket)


def test_a_10_minute_4ms_pass_is_drawn_whole_from_its_envelope(page, console):
    open_view(page, console, "live")
    page.wait_for_function("window.grindforceLive")
    got = page.evaluate("""async ([n, T]) => {
        const L = window.grindforceLive, rows = (%s)(n, T);
        L.clear(); L.setWindow(null); L.expected_s = n * T;
        for (const row of rows) L.push(row);
        const frame = () => new Promise((ok) => requestAnimationFrame(() => requestAnimationFrame(ok)));
        await frame();
        const whole = { drawn: L.drawn, points: L.stack.plots[0].data[0].length, span: L.xSpan(),
                        buffered: L.buffers.length, first: L.stack.plots[0].data[0][0],
                        ymax: Math.max(...L.stack.plots[0].data[2].filter((v) => v !== null)) };
        L.setWindow(10); await frame();
        const strip = { drawn: L.drawn, span: L.xSpan() };
        return { whole, strip };
    }""" % SAMPLES, [N, T])
    w = got["whole"]
    assert w["drawn"] == "envelope" and w["points"] <= 8192 + 2
    assert w["buffered"] < N  # the full-rate buffers hold the last 131 s only ...
    assert w["first"] == 0.0 and w["span"][0] == 0.0 and w["span"][1] == pytest.approx(N * T)  # ... the plot all of it
    assert w["ymax"] == 60.0
    assert got["strip"]["drawn"] == "samples"
    assert got["strip"]["span"][1] - got["strip"]["span"][0] == pytest.approx(10.0)
