// An evaluation's per-goal results (the paper's results figure): a success bar and an SPL bar
// per goal, trained goals apart from unseen ones, the random policy (and each other method
// evaluated on the same scene: HAUSR, the baseline, the planner) beside them, and a table with
// mean length, length ÷ shortest path and SPL.

import { getJSON } from './api.js';
import { h, fmtNumber, fmtPercent, shortId, timeElement } from './dom.js';
import { groupedBars } from './charts.js';

export const METHOD_NAMES = { hausr: 'HAUSR', baseline: 'Baseline (A3C)', planner: 'Planner' };
const METHOD_ORDER = Object.keys(METHOD_NAMES);

function methodName(checkpoint) {
  if (!checkpoint) return 'Policy';
  return METHOD_NAMES[checkpoint.method] || checkpoint.kind;
}

/** Evaluations of other checkpoints on the scene, newest first: [{ job, checkpoint }]. */
async function evaluatedCheckpoints(sceneId, signal) {
  const [{ jobs }, { checkpoints }] = await Promise.all([
    getJSON(`/jobs?kind=evaluate&status=succeeded&scene=${sceneId}&limit=200`, { signal }),
    getJSON(`/checkpoints?scene=${sceneId}&limit=1000`, { signal }),
  ]);
  const byId = new Map(checkpoints.map((c) => [c.id, c]));
  return { jobs, byId };
}

/**
 * The evaluation of `checkpointId` (when an evaluate job of it succeeded), with the newest
 * evaluation of each other method on the same scene (`others`, in METHOD_NAMES' order).
 * Resolves to null when there is none. Only checkpoints an evaluate job has succeeded on are
 * asked for, so nothing 404s.
 */
export async function loadEvaluation({ sceneId, checkpointId, known, signal }) {
  if (!sceneId) {
    if (!known) return null;
    const evaluation = await getJSON(`/checkpoints/${checkpointId}/evaluation`, { signal });
    return { evaluation, checkpoint: null, others: [] };
  }
  const { jobs, byId } = await evaluatedCheckpoints(sceneId, signal);
  if (!known && !jobs.some((j) => j.checkpoint === checkpointId)) return null;
  const evaluation = await getJSON(`/checkpoints/${checkpointId}/evaluation`, { signal });
  const checkpoint = byId.get(checkpointId) || null;
  const method = checkpoint?.method;
  const newest = new Map();
  if (method) {
    for (const job of jobs) {
      const c = byId.get(job.checkpoint);
      if (c && c.method && c.method !== method && !newest.has(c.method)) newest.set(c.method, c);
    }
  }
  const order = (c) => METHOD_ORDER.indexOf(c.method);
  const others = await Promise.all(
    [...newest.values()]
      .sort((a, b) => order(a) - order(b))
      .map(async (c) => ({ checkpoint: c, evaluation: await getJSON(`/checkpoints/${c.id}/evaluation`, { signal }) })),
  );
  return { evaluation, checkpoint, others };
}

function tip(label, goal, row) {
  if (!row) return `Goal ${goal}: ${label} not evaluated`;
  return [
    `Goal ${goal} (${row.trained ? 'trained' : 'unseen'}) — ${label}`,
    `success ${fmtPercent(row.success_rate)} over ${row.episodes} episodes`,
    `mean length ${fmtNumber(row.mean_length)}`,
    `length ÷ shortest ${row.length_ratio == null ? '—' : fmtNumber(row.length_ratio)}`,
    `SPL ${fmtNumber(row.spl)}`,
  ].join('\n');
}

function byGoal(rows) {
  return new Map((rows || []).map((row) => [row.goal, row]));
}

/** Success and SPL cells of each other method's `pick`ed figures (a goal's row or a mean). */
function otherCells(others, pick) {
  return others.map((o) => {
    const row = pick(o);
    return [h('td', { class: 'num' }, row ? fmtPercent(row.success_rate) : '—'), h('td', { class: 'num' }, row ? fmtNumber(row.spl) : '—')];
  });
}

function summaryRow(label, summary, others, key, randomSummary) {
  if (!summary) return null;
  return h(
    'tr',
    { class: 'summary-row' },
    h('th', { scope: 'row', colspan: 3 }, `${label} (${summary.goals} goal${summary.goals === 1 ? '' : 's'})`),
    h('td', { class: 'num' }, fmtPercent(summary.success_rate)),
    h('td', { class: 'num' }, fmtNumber(summary.mean_length)),
    h('td', { class: 'num' }, summary.length_ratio == null ? '—' : fmtNumber(summary.length_ratio)),
    h('td', { class: 'num' }, fmtNumber(summary.spl)),
    h('td', {}, ''),
    otherCells(others, (o) => o.report[key]),
    h('td', { class: 'num' }, randomSummary ? fmtPercent(randomSummary.success_rate) : '—'),
    h('td', { class: 'num' }, randomSummary ? fmtNumber(randomSummary.spl) : '—'),
  );
}

/** The per-goal figure and table. */
/** Which room an evaluation was in, and whether the checkpoint trained there. */
function roomNote(report, scenes) {
  if (!report.room) return '';
  const scene = scenes && scenes.get(report.room);
  const name = scene ? scene.name : shortId(report.room);
  const how = report.room_known === false ? 'zero-shot: never trained there, every goal unseen' : 'trained there';
  return ` · in room ${name} (${how})`;
}

export function evaluationView({ evaluation, checkpoint, others = [], scenes }) {
  const report = evaluation.report || {};
  const rows = report.goals || [];
  const random = byGoal(report.random);
  const name = methodName(checkpoint);
  const compared = others.map((o) => ({
    checkpoint: o.checkpoint,
    name: methodName(o.checkpoint),
    report: o.evaluation.report || {},
    rows: byGoal(o.evaluation.report?.goals),
  }));
  const ordered = [...rows.filter((r) => r.trained), ...rows.filter((r) => !r.trained)];

  // Success alone says little in a small room, where a random walk reaches every goal too;
  // SPL, beside it, says how directly the goals were reached.
  const series = [{ key: 'policy', name, rows: byGoal(ordered), tip: (goal, row) => tip(name, goal, row) }];
  // The random walk is grey in every chart; the other methods take the remaining colours.
  compared.forEach((o, i) => series.push({ key: o.checkpoint.method, name: o.name, rows: o.rows, tone: [1, 3][i] ?? 1, tip: (goal, row) => tip(o.name, goal, row) }));
  series.push({ key: 'random', name: 'Random policy', rows: random, tone: 2, tip: (goal, row) => tip('random policy', goal, row) });

  const chart = groupedBars({
    title: 'Success rate and SPL per goal',
    categories: ordered.map((r) => ({ key: r.goal, label: String(r.goal), group: r.trained ? 'trained' : 'unseen' })),
    series,
    panels: [
      { key: 'success_rate', label: 'Success rate', format: fmtPercent, yMax: 1 },
      { key: 'spl', label: 'SPL', format: (v) => fmtNumber(v, 2), yMax: 1 },
    ],
  });

  const head = h(
    'thead',
    {},
    h(
      'tr',
      {},
      h('th', { scope: 'col', rowspan: 2 }, 'Goal'),
      h('th', { scope: 'col', rowspan: 2 }, 'Trained on'),
      h('th', { scope: 'col', rowspan: 2, class: 'num' }, 'Episodes'),
      h('th', { scope: 'colgroup', colspan: 5, class: 'group-head' }, name),
      compared.map((o) => h('th', { scope: 'colgroup', colspan: 2, class: 'group-head' }, o.name)),
      h('th', { scope: 'colgroup', colspan: 2, class: 'group-head' }, 'Random policy'),
    ),
    h(
      'tr',
      {},
      ['Success', 'Mean length', 'Length ÷ shortest', 'SPL', 'Mean shortest'].map((label) => h('th', { scope: 'col', class: 'num' }, label)),
      compared.map(() => ['Success', 'SPL'].map((label) => h('th', { scope: 'col', class: 'num' }, label))),
      ['Success', 'SPL'].map((label) => h('th', { scope: 'col', class: 'num' }, label)),
    ),
  );
  const body = h(
    'tbody',
    {},
    ordered.map((r) => {
      const rr = random.get(r.goal);
      return h(
        'tr',
        { dataset: { goal: r.goal } },
        h('th', { scope: 'row' }, String(r.goal)),
        h('td', {}, r.trained ? h('span', { class: 'badge trained' }, 'trained') : h('span', { class: 'badge unseen' }, 'unseen')),
        h('td', { class: 'num' }, fmtNumber(r.episodes)),
        h('td', { class: 'num' }, fmtPercent(r.success_rate)),
        h('td', { class: 'num' }, fmtNumber(r.mean_length)),
        h('td', { class: 'num' }, r.length_ratio == null ? '—' : fmtNumber(r.length_ratio)),
        h('td', { class: 'num' }, fmtNumber(r.spl)),
        h('td', { class: 'num' }, fmtNumber(r.mean_shortest)),
        otherCells(compared, (o) => o.rows.get(r.goal)),
        h('td', { class: 'num' }, rr ? fmtPercent(rr.success_rate) : '—'),
        h('td', { class: 'num' }, rr ? fmtNumber(rr.spl) : '—'),
      );
    }),
  );
  const foot = h(
    'tfoot',
    {},
    summaryRow('Mean over trained goals', report.trained_mean, compared, 'trained_mean', report.random_trained_mean),
    summaryRow('Mean over unseen goals', report.unseen_mean, compared, 'unseen_mean', report.random_unseen_mean),
  );
  const table = h('table', { class: 'eval-table' }, h('caption', {}, 'Per-goal figures'), head, body, foot);

  return h(
    'div',
    { class: 'evaluation' },
    h(
      'p',
      { class: 'muted' },
      `${name} checkpoint ${shortId(evaluation.checkpoint)} · ${report.episodes ?? '?'} episodes per goal · at most ${report.max_steps ?? '?'} steps · ${report.greedy ? 'greedy actions' : 'actions sampled from π'} · evaluated `,
      timeElement(evaluation.created_at),
      roomNote(report, scenes),
      compared.length ? ` · compared with ${compared.map((o) => `${o.name} checkpoint ${shortId(o.checkpoint.id)}`).join(', ')}` : '',
    ),
    chart,
    h('div', { class: 'table-wrap' }, table),
  );
}
