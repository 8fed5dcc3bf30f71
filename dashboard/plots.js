// Plain-SVG plots for the dashboard: a line chart (training curves) and the Pareto front of
// an evaluation (efficiency vs safety returns, one labelled point per preference). No
// library, nothing fetched; every plot is an <svg role="img"> with a text description.
'use strict';
(function () {
  const NS = 'http://www.w3.org/2000/svg';

  function el(tag, attrs, text) {
    const e = document.createElementNS(NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, String(v));
    if (text !== undefined) e.textContent = text;
    return e;
  }

  // About n "nice" ticks (1, 2, 5 × 10^k steps) covering [lo, hi].
  function ticks(lo, hi, n) {
    if (!(hi > lo)) return [lo];
    const raw = (hi - lo) / Math.max(1, n);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    out.decimals = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
    return out;
  }
  // A tick label with as many decimals as the tick step needs.
  function tickText(t, list) { return list.decimals !== undefined && list.decimals <= 6 ? t.toFixed(list.decimals) : fmt(t); }

  function fmt(v) {
    const a = Math.abs(v);
    if (Number.isInteger(v) && a < 1e6) return String(v);
    if (a >= 1000 || a < 0.001) return v.toExponential(1);
    if (a >= 100) return v.toFixed(0);
    if (a >= 10) return v.toFixed(1);
    if (a >= 1) return v.toFixed(2);
    return v.toPrecision(2);
  }

  // Domain with padding; a flat series gets a unit-wide band.
  function extent(values, pad) {
    let lo = Math.min(...values), hi = Math.max(...values);
    if (!isFinite(lo) || !isFinite(hi)) return [0, 1];
    if (hi - lo < 1e-12) { const d = Math.abs(lo) > 0 ? Math.abs(lo) * 0.1 : 0.5; lo -= d; hi += d; }
    const p = (hi - lo) * pad;
    return [lo - p, hi + p];
  }

  // Ticks of a log10 axis over [lo, hi] (both > 0, given as log10 values): the powers of ten
  // inside, or 2 and 5 times them when the range is under a decade.
  function logTicks(lo, hi) {
    const out = [];
    for (let e = Math.floor(lo); e <= Math.ceil(hi); ++e)
      for (const m of hi - lo < 1.2 ? [1, 2, 5] : [1]) {
        const v = Math.log10(m) + e;
        if (v >= lo - 1e-9 && v <= hi + 1e-9) out.push(v);
      }
    return out.length ? out : [lo];
  }

  // yLog: the y values are log10 of the data; ticks are labelled with the data's values.
  function frame(svg, box, xd, yd, xlabel, ylabel, yLog) {
    const sx = (v) => box.x + ((v - xd[0]) / (xd[1] - xd[0])) * box.w;
    const sy = (v) => box.y + box.h - ((v - yd[0]) / (yd[1] - yd[0])) * box.h;
    const grid = el('g', { class: 'grid' }), axis = el('g', { class: 'axis' });
    const xt = ticks(xd[0], xd[1], 5), yt = yLog ? logTicks(yd[0], yd[1]) : ticks(yd[0], yd[1], 4);
    const ytext = (t) => (yLog ? fmt(Number(Math.pow(10, t).toPrecision(2))) : tickText(t, yt));
    for (const t of xt) {
      grid.appendChild(el('line', { x1: sx(t), x2: sx(t), y1: box.y, y2: box.y + box.h }));
      axis.appendChild(el('line', { x1: sx(t), x2: sx(t), y1: box.y + box.h, y2: box.y + box.h + 4 }));
      axis.appendChild(el('text', { x: sx(t), y: box.y + box.h + 16, 'text-anchor': 'middle' }, tickText(t, xt)));
    }
    for (const t of yt) {
      grid.appendChild(el('line', { x1: box.x, x2: box.x + box.w, y1: sy(t), y2: sy(t) }));
      axis.appendChild(el('line', { x1: box.x - 4, x2: box.x, y1: sy(t), y2: sy(t) }));
      axis.appendChild(el('text', { x: box.x - 6, y: sy(t) + 4, 'text-anchor': 'end' }, ytext(t)));
    }
    axis.appendChild(el('path', { d: `M${box.x},${box.y}V${box.y + box.h}H${box.x + box.w}`, fill: 'none' }));
    axis.appendChild(el('text', { x: box.x + box.w / 2, y: box.y + box.h + 32, 'text-anchor': 'middle' }, xlabel));
    axis.appendChild(el('text', { x: 14, y: box.y + box.h / 2, 'text-anchor': 'middle',
                                  transform: `rotate(-90 14 ${box.y + box.h / 2})` }, ylabel));
    svg.appendChild(grid);
    svg.appendChild(axis);
    return { sx, sy };
  }

  // series: [{x, y}] (finite values only are drawn). opts: title, xlabel, ylabel, width,
  // height, color; yDomain [lo, hi] fixes the y axis (values outside are clamped to it, e.g. a
  // success rate to [0, 1]); logY draws log10(y) (positive values only; learning rates);
  // step draws a staircase (a counter such as a round number holds its value until the next
  // point). Returns the <svg>.
  function lineChart(series, opts) {
    const W = opts.width || 560, H = opts.height || 220;
    const logY = !!opts.logY;
    let pts = series.filter((p) => isFinite(p.x) && isFinite(p.y) && (!logY || p.y > 0));
    if (opts.yDomain) pts = pts.map((p) => ({ x: p.x, y: Math.min(opts.yDomain[1], Math.max(opts.yDomain[0], p.y)) }));
    const yv = (p) => (logY ? Math.log10(p.y) : p.y);
    const last = pts.length ? pts[pts.length - 1] : null;
    const desc = `${opts.title}: ${pts.length} points` + (last ? `, last ${fmt(last.y)} at ${opts.xlabel} ${fmt(last.x)}` : '');
    const svg = el('svg', { class: 'plot line-chart', viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: 'img', 'aria-label': desc });
    svg.appendChild(el('title', {}, desc));
    svg.appendChild(el('text', { x: 48, y: 16, class: 'title' }, opts.title));
    if (last) svg.appendChild(el('text', { x: W - 10, y: 16, 'text-anchor': 'end' }, `latest value ${fmt(last.y)}`));
    const box = { x: 62, y: 26, w: W - 78, h: H - 70 };
    const xd = extent(pts.map((p) => p.x), 0);
    const yd = opts.yDomain ? opts.yDomain.slice() : extent(pts.map(yv), 0.08);
    const { sx, sy } = frame(svg, box, xd, yd, opts.xlabel, opts.ylabel || '', logY);
    if (pts.length) {
      const d = pts.map((p, i) => {
        const x = sx(p.x).toFixed(1), y = sy(yv(p)).toFixed(1);
        return !i ? `M${x},${y}` : opts.step ? `H${x}V${y}` : `L${x},${y}`;
      }).join('');
      svg.appendChild(el('path', { d, fill: 'none', stroke: opts.color || '#0b5cad', 'stroke-width': 1.6, class: 'series' }));
      if (pts.length <= 40)
        for (const p of pts) svg.appendChild(el('circle', { cx: sx(p.x), cy: sy(yv(p)), r: 2.5, fill: opts.color || '#0b5cad' }));
    }
    return svg;
  }

  // points: [[efficiency, safety]], labels: one per point. Higher is better on both axes.
  // Non-dominated points are filled and joined by the front's staircase; dominated ones are
  // hollow.
  function paretoPlot(points, labels, opts) {
    const W = opts.width || 560, H = opts.height || 380;
    const valid = points.map((p, i) => ({ e: p[0], s: p[1], label: labels[i] ?? String(i + 1) }))
                        .filter((p) => isFinite(p.e) && isFinite(p.s));
    const dominated = (p) => valid.some((q) => q !== p && q.e >= p.e && q.s >= p.s && (q.e > p.e || q.s > p.s));
    const desc = `Pareto front, ${opts.title}: ` +
      valid.map((p) => `${p.label} (efficiency ${p.e.toFixed(2)}, safety ${p.s.toFixed(2)})`).join('; ');
    const svg = el('svg', { class: 'plot pareto', viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: 'img', 'aria-label': desc });
    svg.appendChild(el('title', {}, desc));
    svg.appendChild(el('text', { x: 56, y: 16, class: 'title' }, opts.title));
    const box = { x: 60, y: 28, w: W - 90, h: H - 76 };
    const xd = extent(valid.map((p) => p.e), 0.15), yd = extent(valid.map((p) => p.s), 0.15);
    const { sx, sy } = frame(svg, box, xd, yd, 'efficiency return (mean per episode)', 'safety return');
    const front = valid.filter((p) => !dominated(p)).sort((a, b) => a.e - b.e);
    if (front.length > 1) {
      let d = `M${sx(front[0].e)},${sy(front[0].s)}`;
      for (let i = 1; i < front.length; ++i) d += `V${sy(front[i].s)}H${sx(front[i].e)}`;
      svg.appendChild(el('path', { d, fill: 'none', stroke: '#8c959f', 'stroke-dasharray': '4 3', class: 'staircase' }));
    }
    // Labels of coincident or close points are stacked instead of drawn over each other.
    const placed = [];
    const colors = ['#0b5cad', '#b42318', '#1a7f37', '#8250df', '#bc4c00', '#0a7e8c', '#6e7781', '#a40e26'];
    valid.forEach((p, i) => {
      const c = colors[i % colors.length], dom = dominated(p);
      const g = el('g', { class: 'pareto-point-group' });
      const dot = el('circle', { cx: sx(p.e), cy: sy(p.s), r: 6, class: 'pareto-point', 'data-label': p.label,
                                 fill: dom ? '#fff' : c, stroke: c, 'stroke-width': 2 });
      dot.appendChild(el('title', {}, `${p.label}: efficiency ${p.e.toFixed(2)}, safety ${p.s.toFixed(2)}${dom ? ' (dominated)' : ''}`));
      g.appendChild(dot);
      const right = sx(p.e) < box.x + box.w - 90;
      const lx = sx(p.e) + (right ? 9 : -9);
      let ly = sy(p.s) - 8;
      while (placed.some(([x, y]) => Math.abs(x - lx) < 70 && Math.abs(y - ly) < 13)) ly += 13;
      placed.push([lx, ly]);
      g.appendChild(el('text', { x: lx, y: ly, 'text-anchor': right ? 'start' : 'end', style: 'fill:' + c, class: 'pareto-label' }, p.label));
      svg.appendChild(g);
    });
    return svg;
  }

  // Several fronts on one plot with fixed axes: fronts = [{name, points: [[e, s]], labels,
  // spread: [[se_e, se_s]] (standard errors, or null), n: [episodes]}], opts.domain =
  // {x: [lo, hi], y: [lo, hi]} so that every choice of fronts is drawn on the same axes. Each
  // front has a colour and its staircase; each point an error bar of ±1 standard error on each
  // axis. Returns the <svg> (legend included).
  function paretoCompare(fronts, opts) {
    const W = opts.width || 560, H = (opts.height || 380) + 18 * Math.ceil(fronts.length / 2);
    const colors = ['#0b5cad', '#b42318', '#1a7f37', '#8250df', '#bc4c00', '#0a7e8c', '#6e7781', '#a40e26'];
    const desc = `Pareto fronts compared, ${opts.title}: ` + fronts.map((f) => `${f.name} (${f.points.length} points)`).join('; ');
    const svg = el('svg', { class: 'plot pareto-compare', viewBox: `0 0 ${W} ${H}`, width: W, height: H, role: 'img', 'aria-label': desc });
    svg.appendChild(el('title', {}, desc));
    svg.appendChild(el('text', { x: 56, y: 16, class: 'title' }, opts.title));
    const box = { x: 60, y: 28, w: W - 90, h: (opts.height || 380) - 76 };
    const { sx, sy } = frame(svg, box, opts.domain.x, opts.domain.y, 'efficiency return (mean per episode)', 'safety return');
    fronts.forEach((f, k) => {
      const c = colors[k % colors.length];
      const g = el('g', { class: 'compare-front', 'data-front': f.name });
      const pts = f.points.map((p, i) => ({ e: p[0], s: p[1], se: (f.spread || [])[i], label: (f.labels || [])[i] ?? String(i + 1), n: (f.n || [])[i] }))
                          .filter((p) => isFinite(p.e) && isFinite(p.s));
      const dominated = (p) => pts.some((q) => q !== p && q.e >= p.e && q.s >= p.s && (q.e > p.e || q.s > p.s));
      const front = pts.filter((p) => !dominated(p)).sort((a, b) => a.e - b.e);
      if (front.length > 1) {
        let d = `M${sx(front[0].e)},${sy(front[0].s)}`;
        for (let i = 1; i < front.length; ++i) d += `V${sy(front[i].s)}H${sx(front[i].e)}`;
        g.appendChild(el('path', { d, fill: 'none', stroke: c, 'stroke-dasharray': '4 3', 'stroke-opacity': 0.8 }));
      }
      for (const p of pts) {
        if (p.se && isFinite(p.se[0]) && isFinite(p.se[1])) {
          g.appendChild(el('line', { x1: sx(p.e - p.se[0]), x2: sx(p.e + p.se[0]), y1: sy(p.s), y2: sy(p.s), stroke: c, class: 'error-bar' }));
          g.appendChild(el('line', { x1: sx(p.e), x2: sx(p.e), y1: sy(p.s - p.se[1]), y2: sy(p.s + p.se[1]), stroke: c, class: 'error-bar' }));
        }
        const dot = el('circle', { cx: sx(p.e), cy: sy(p.s), r: 4.5, fill: dominated(p) ? '#fff' : c, stroke: c, 'stroke-width': 2, class: 'compare-point' });
        const se = p.se ? ` ± ${p.se[0].toFixed(2)}, ± ${p.se[1].toFixed(2)} (standard error)` : '';
        dot.appendChild(el('title', {}, `${f.name}, ${p.label}: efficiency ${p.e.toFixed(2)}, safety ${p.s.toFixed(2)}${se}${p.n ? `, ${p.n} episodes` : ''}`));
        g.appendChild(dot);
      }
      svg.appendChild(g);
      const lx = 60 + (k % 2) * (W - 90) / 2, ly = (opts.height || 380) - 20 + 18 * Math.floor(k / 2);
      svg.appendChild(el('circle', { cx: lx + 5, cy: ly - 4, r: 5, fill: c }));
      svg.appendChild(el('text', { x: lx + 15, y: ly, class: 'legend' }, f.name));
    });
    return svg;
  }

  window.SievePlots = { lineChart, paretoPlot, paretoCompare, extent, fmt };
})();
