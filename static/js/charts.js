// Inline SVG charts: a line chart of a metric against steps, and grouped bars per goal.

import { h, s, clear, fmtNumber } from './dom.js';

const W = 360;
const H = 190;
const M = { left: 50, right: 14, top: 12, bottom: 30 };
const MAX_DRAWN_POINTS = 800;

/** Round tick positions covering [min, max]. */
export function niceTicks(min, max, count = 4) {
  let lo = min;
  let hi = max;
  if (!Number.isFinite(lo) || !Number.isFinite(hi)) return { lo: 0, hi: 1, ticks: [0, 0.5, 1] };
  if (lo === hi) {
    const pad = Math.abs(lo) * 0.1 || 1;
    lo -= pad;
    hi += pad;
  }
  const rough = (hi - lo) / count;
  const magnitude = 10 ** Math.floor(Math.log10(rough));
  const norm = rough / magnitude;
  const step = (norm < 1.5 ? 1 : norm < 3 ? 2 : norm < 7 ? 5 : 10) * magnitude;
  const decimals = Math.max(0, -Math.floor(Math.log10(step)));
  const round = (v) => Number(v.toFixed(Math.min(decimals, 20))) || 0;
  const firstIndex = Math.floor(lo / step);
  const lastIndex = Math.ceil(hi / step);
  const ticks = [];
  for (let i = firstIndex; i <= lastIndex; i += 1) ticks.push(round(i * step));
  return { lo: ticks[0], hi: ticks[ticks.length - 1], ticks };
}

/** 1500 → "1.5k", 2000000 → "2M". */
export function fmtCompact(value) {
  const abs = Math.abs(value);
  if (abs >= 1e6) return `${Number((value / 1e6).toPrecision(3))}M`;
  if (abs >= 1e3) return `${Number((value / 1e3).toPrecision(3))}k`;
  return fmtNumber(value, 2);
}

function thin(points) {
  if (points.length <= MAX_DRAWN_POINTS) return points;
  const stride = Math.ceil(points.length / MAX_DRAWN_POINTS);
  const kept = points.filter((_, i) => i % stride === 0);
  if (kept[kept.length - 1] !== points[points.length - 1]) kept.push(points[points.length - 1]);
  return kept;
}

/**
 * A line chart of [step, value] points. Returns { el, update(points), compare(series) };
 * `update` redraws one line (live series call it on each progress event), `compare` draws
 * several on the same axes, `series` being [{ name, points }] with the first the primary.
 */
export function lineChart({ title, key, format = fmtNumber, xLabel = 'steps', fixedRange }) {
  const latest = h('span', { class: 'chart-latest' });
  const legend = h('ul', { class: 'legend', hidden: true });
  const svg = s('svg', {
    viewBox: `0 0 ${W} ${H}`,
    class: 'line-chart',
    role: 'img',
    'aria-label': `${title} against ${xLabel}`,
  });
  const empty = h('p', { class: 'chart-empty muted' }, 'Waiting for the first report…');
  const figure = h(
    'figure',
    { class: 'chart', dataset: { metric: key } },
    h('figcaption', {}, h('span', { class: 'chart-title' }, title), latest, legend),
    svg,
    empty,
  );
  let lines = [{ name: title, points: [] }];
  let scale = null;

  const tip = s('g', { class: 'chart-tip', visibility: 'hidden' });
  const tipLine = s('line', { y1: M.top, y2: H - M.bottom });
  const tipDot = s('circle', { r: 3.5 });
  const tipBox = s('rect', { rx: 3, height: 18 });
  const tipText = s('text', { 'dominant-baseline': 'middle' });
  tip.append(tipLine, tipDot, tipBox, tipText);

  function draw() {
    clear(svg);
    const finite = lines.map((line) => line.points.filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y)));
    const points = finite[0];
    const everyPoint = finite.flat();
    empty.hidden = everyPoint.length > 0;
    svg.classList.toggle('is-empty', everyPoint.length === 0);
    figure.dataset.points = String(points.length);
    figure.dataset.seriesPoints = finite.map((line) => line.length).join(',');
    if (!everyPoint.length) {
      latest.textContent = '';
      scale = null;
      return;
    }
    // A compared line may have points before the primary one has any.
    const last = points.length ? points[points.length - 1] : null;
    latest.textContent = last ? format(last[1]) : '';
    const xs = everyPoint.map((p) => p[0]);
    const ys = everyPoint.map((p) => p[1]);
    const xMin = Math.min(...xs);
    const xMax = Math.max(...xs);
    const yr = fixedRange
      ? { lo: fixedRange[0], hi: fixedRange[1], ticks: niceTicks(fixedRange[0], fixedRange[1], 4).ticks }
      : niceTicks(Math.min(...ys), Math.max(...ys), 4);
    const xr = niceTicks(xMin === xMax ? 0 : xMin, xMax, 4);
    const px = (x) => M.left + ((x - xr.lo) / (xr.hi - xr.lo || 1)) * (W - M.left - M.right);
    const py = (y) => H - M.bottom - ((y - yr.lo) / (yr.hi - yr.lo || 1)) * (H - M.top - M.bottom);
    scale = { px, py, points };

    const grid = s('g', { class: 'chart-grid' });
    for (const t of yr.ticks) {
      const y = py(t);
      grid.append(
        s('line', { x1: M.left, x2: W - M.right, y1: y, y2: y }),
        s('text', { x: M.left - 6, y, 'text-anchor': 'end', 'dominant-baseline': 'middle' }, format(t)),
      );
    }
    for (const t of xr.ticks) {
      const x = px(t);
      grid.append(
        s('line', { class: 'tick', x1: x, x2: x, y1: H - M.bottom, y2: H - M.bottom + 4 }),
        s('text', { x, y: H - M.bottom + 15, 'text-anchor': 'middle' }, fmtCompact(t)),
      );
    }
    grid.append(
      s('line', { class: 'axis', x1: M.left, x2: W - M.right, y1: H - M.bottom, y2: H - M.bottom }),
      s('text', { class: 'axis-label', x: W - M.right, y: H - 3, 'text-anchor': 'end' }, xLabel),
    );
    svg.append(grid);

    // The primary line last, so that it is drawn over the others.
    for (let index = finite.length - 1; index >= 0; index -= 1) {
      const drawn = thin(finite[index]);
      if (drawn.length > 1) {
        const d = drawn.map(([x, y], i) => `${i ? 'L' : 'M'}${px(x).toFixed(1)},${py(y).toFixed(1)}`).join('');
        svg.append(s('path', { class: `chart-line series-${index}`, d, dataset: { series: index } }));
      }
      const end = drawn[drawn.length - 1];
      if (end) svg.append(s('circle', { class: `chart-last series-${index}`, cx: px(end[0]), cy: py(end[1]), r: 3 }));
    }
    svg.append(tip);
    svg.setAttribute(
      'aria-label',
      last ? `${title} against ${xLabel}: ${points.length} points, latest ${format(last[1])} at step ${fmtNumber(last[0])}` : `${title} against ${xLabel}: no points of its own yet`,
    );
  }

  function showTip(event) {
    if (!scale || !scale.points.length) return;
    const matrix = svg.getScreenCTM();
    if (!matrix) return;
    const point = new DOMPoint(event.clientX, event.clientY).matrixTransform(matrix.inverse());
    let best = scale.points[0];
    for (const p of scale.points) {
      if (Math.abs(scale.px(p[0]) - point.x) < Math.abs(scale.px(best[0]) - point.x)) best = p;
    }
    const x = scale.px(best[0]);
    const y = scale.py(best[1]);
    tipLine.setAttribute('x1', x);
    tipLine.setAttribute('x2', x);
    tipDot.setAttribute('cx', x);
    tipDot.setAttribute('cy', y);
    tipText.textContent = `${fmtNumber(best[0])}: ${format(best[1])}`;
    const width = tipText.textContent.length * 6.2 + 10;
    const left = Math.min(Math.max(x - width / 2, M.left), W - M.right - width);
    tipBox.setAttribute('x', left);
    tipBox.setAttribute('y', M.top - 2);
    tipBox.setAttribute('width', width);
    tipText.setAttribute('x', left + 5);
    tipText.setAttribute('y', M.top + 7);
    tip.setAttribute('visibility', 'visible');
  }
  svg.addEventListener('pointermove', showTip);
  svg.addEventListener('pointerleave', () => tip.setAttribute('visibility', 'hidden'));

  draw();
  return {
    el: figure,
    update(points) {
      lines = [{ name: title, points }];
      legend.hidden = true;
      draw();
    },
    compare(series) {
      lines = series.length ? series : [{ name: title, points: [] }];
      clear(legend).append(...lines.map((line, i) => h('li', {}, h('span', { class: `swatch series-${i}`, 'aria-hidden': 'true' }), line.name)));
      legend.hidden = lines.length < 2;
      draw();
    },
  };
}

/**
 * Grouped bars: one group of bars per category (a goal), one bar per series, in one panel per
 * figure (`panels`: [{ key, label, format, yMax }], such as success and SPL), all under one
 * legend. Categories carry a `group` ('trained' or 'unseen'), drawn apart with a label.
 * `series` items are { key, name, rows: Map(categoryKey → row), tip(category, row), tone? }, a
 * panel's bar being `row[panel.key]`; the first series is the primary. `tone` picks the colour
 * (`--series-N`; by default the series' place), so one series keeps its colour in every chart.
 */
export function groupedBars({ title, categories, series, panels }) {
  const legend = h(
    'ul',
    { class: 'legend' },
    series.map((serie, si) => h('li', { dataset: { series: serie.key } }, h('span', { class: `swatch series-${serie.tone ?? si}`, 'aria-hidden': 'true' }), serie.name)),
  );
  return h(
    'figure',
    { class: 'chart bars' },
    h('figcaption', {}, h('span', { class: 'chart-title' }, title), legend),
    h('div', { class: 'bar-panels' }, panels.map((panel) => h('div', { class: 'scroll-x' }, barPanel(panel, categories, series)))),
  );
}

/** One panel of `groupedBars`: the bars of `panel.key`, with its value axis labelled. */
function barPanel(panel, categories, series) {
  const { key, label, format, yMax = 1 } = panel;
  const barWidth = series.length > 2 ? 16 : 20;
  const gap = 16;
  const groupGap = 28;
  const groupWidth = series.length * barWidth + gap;
  const groups = [];
  for (const category of categories) {
    const last = groups[groups.length - 1];
    if (last && last.name === category.group) last.items.push(category);
    else groups.push({ name: category.group, items: [category] });
  }
  // Room for the panel's title above the unseen goals' band.
  const top = 32;
  const bottom = 36;
  // Room for the rotated axis label left of the tick labels.
  const left = 56;
  const innerWidth = categories.length * groupWidth + (groups.length - 1) * groupGap;
  const width = Math.max(320, left + innerWidth + 12);
  const height = 240;
  const py = (v) => height - bottom - (Math.min(v, yMax) / yMax) * (height - top - bottom);
  const svg = s('svg', {
    viewBox: `0 0 ${width} ${height}`,
    width,
    height,
    class: 'bar-chart per-goal',
    role: 'img',
    dataset: { figure: key },
    'aria-label': `${label} per goal: ${categories.length} goals, ${series.map((serie) => serie.name).join(', ')}; the table below has the figures`,
  });
  const grid = s('g', { class: 'chart-grid' });
  for (const t of [0, 0.25, 0.5, 0.75, 1].map((f) => f * yMax)) {
    grid.append(
      s('line', { x1: left, x2: width - 8, y1: py(t), y2: py(t) }),
      s('text', { x: left - 6, y: py(t), 'text-anchor': 'end', 'dominant-baseline': 'middle' }, format(t)),
    );
  }
  const middle = (top + height - bottom) / 2;
  grid.append(s('text', { class: 'axis-label', x: 12, y: middle, 'text-anchor': 'middle', transform: `rotate(-90 12 ${middle})` }, label));
  svg.append(grid);

  let x = left + gap / 2;
  groups.forEach((group, gi) => {
    if (gi > 0) x += groupGap;
    const start = x;
    for (const category of group.items) {
      series.forEach((serie, si) => {
        const row = serie.rows.get(category.key);
        const value = row ? Number(row[key]) : NaN;
        if (!Number.isFinite(value)) return;
        const y = py(value);
        svg.append(
          s(
            'rect',
            {
              class: `bar series-${serie.tone ?? si} ${si === 0 ? 'primary' : ''} group-${group.name}`,
              x: x + si * barWidth,
              y,
              width: barWidth - 2,
              height: Math.max(0.5, height - bottom - y),
              dataset: { goal: category.key, series: serie.key, value: String(value) },
            },
            s('title', {}, serie.tip(category.key, row)),
          ),
        );
      });
      svg.append(
        s(
          'text',
          { class: 'bar-label', x: x + (series.length * barWidth) / 2 - 1, y: height - bottom + 13, 'text-anchor': 'middle' },
          category.label,
        ),
      );
      x += groupWidth;
    }
    const end = x - gap;
    svg.append(
      s('line', { class: `group-rule group-${group.name}`, x1: start, x2: end, y1: height - bottom + 20, y2: height - bottom + 20 }),
      s(
        'text',
        { class: `group-label group-${group.name}`, x: (start + end) / 2, y: height - 4, 'text-anchor': 'middle' },
        group.name === 'trained' ? 'trained goals' : 'unseen goals',
      ),
    );
    if (group.name === 'unseen') {
      svg.prepend(s('rect', { class: 'unseen-band', x: start - gap / 2, y: top - 14, width: end - start + gap, height: height - top - bottom + 14 }));
    }
  });
  svg.append(s('line', { class: 'axis', x1: left, x2: width - 8, y1: py(0), y2: py(0) }));
  svg.append(s('text', { class: 'panel-title', x: left, y: 12 }, `${label} per goal`));
  return svg;
}
