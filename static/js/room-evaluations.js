// A checkpoint of several rooms, evaluated room by room: one row per room from the newest
// evaluate job run in it (trained goals and held-out goals, a random walk beside), rooms it
// never trained in marked zero-shot, and each room's per-goal rows one click away.

import { getJSON } from './api.js';
import { h, fmtPercent, fmtNumber, shortId, timeElement } from './dom.js';
import { sceneLink } from './common.js';

/** The checkpoint's rooms and its newest evaluation in each: { rooms, byRoom, zeroShot }. */
export async function loadRoomEvaluations(checkpointId, signal) {
  const [checkpoint, { evaluations }] = await Promise.all([
    getJSON(`/checkpoints/${checkpointId}`, { signal }),
    getJSON(`/checkpoints/${checkpointId}/evaluations`, { signal }),
  ]);
  const byRoom = new Map();
  // Newest first, so the first evaluation seen in a room is the one shown.
  for (const evaluation of evaluations) {
    const room = evaluation.report && evaluation.report.room;
    if (room && !byRoom.has(room)) byRoom.set(room, evaluation);
  }
  const rooms = checkpoint.scenes || [];
  const known = new Set(rooms.map((r) => r.key));
  const zeroShot = [...byRoom.keys()].filter((room) => !known.has(room));
  return { checkpoint, rooms, byRoom, zeroShot };
}

/** A success and an SPL cell, named `figure` (trained, held-out, random-trained, …). */
function pair(summary, figure) {
  return [
    h('td', { class: 'num', dataset: { figure: `${figure}-success` } }, summary ? fmtPercent(summary.success_rate) : '—'),
    h('td', { class: 'num', dataset: { figure: `${figure}-spl` } }, summary ? fmtNumber(summary.spl) : '—'),
  ];
}

function goalPair(row, shown, figure) {
  return pair(shown ? row : null, figure);
}

/** Per-goal rows of one room's evaluation, hidden until its row's button opens them. */
function goalRows(room, report) {
  const random = new Map((report.random || []).map((r) => [r.goal, r]));
  const goals = report.goals || [];
  const ordered = [...goals.filter((g) => g.trained), ...goals.filter((g) => !g.trained)];
  return ordered.map((g) =>
    h(
      'tr',
      { class: 'goal-row', hidden: true, dataset: { room, goal: g.goal, trained: g.trained } },
      h('th', { scope: 'row', class: 'goal-cell' }, `goal ${g.goal}`),
      h('td', {}, g.trained ? h('span', { class: 'badge trained' }, 'trained') : h('span', { class: 'badge unseen' }, 'unseen')),
      goalPair(g, g.trained, 'trained'),
      goalPair(g, !g.trained, 'held-out'),
      goalPair(random.get(g.goal), g.trained, 'random-trained'),
      goalPair(random.get(g.goal), !g.trained, 'random-held-out'),
      h('td', { class: 'num' }, `${fmtNumber(g.episodes)} episodes`),
    ),
  );
}

function roomRow({ key, name, known, evaluation, scenes, newEvaluation }) {
  const place = scenes && scenes.has(key) ? sceneLink(key, scenes) : h('span', {}, name || shortId(key));
  const badge = known ? h('span', { class: 'badge trained' }, 'trained there') : h('span', { class: 'badge unseen' }, 'zero-shot');
  if (!evaluation) {
    return [
      h(
        'tr',
        { class: 'room-row', dataset: { room: key, known, evaluated: false } },
        h('th', { scope: 'row' }, place),
        h('td', {}, badge),
        h('td', { colspan: 9, class: 'muted' }, 'not evaluated yet — ', h('a', { href: newEvaluation(key) }, 'evaluate it in this room')),
      ),
    ];
  }
  const report = evaluation.report || {};
  const rows = goalRows(key, report);
  const toggle = h('button', { type: 'button', class: 'link-button', 'aria-expanded': 'false' }, `per goal (${rows.length})`);
  toggle.addEventListener('click', () => {
    const open = toggle.getAttribute('aria-expanded') !== 'true';
    toggle.setAttribute('aria-expanded', String(open));
    for (const row of rows) row.hidden = !open;
  });
  return [
    h(
      'tr',
      { class: 'room-row', dataset: { room: key, known, evaluated: true } },
      h('th', { scope: 'row' }, place, ' ', toggle),
      h('td', {}, badge),
      pair(report.trained_mean, 'trained'),
      pair(report.unseen_mean, 'held-out'),
      pair(report.random_trained_mean, 'random-trained'),
      pair(report.random_unseen_mean, 'random-held-out'),
      h(
        'td',
        { class: 'evaluated-by' },
        evaluation.job ? h('a', { href: `#/jobs/${evaluation.job}` }, `job ${shortId(evaluation.job)}`) : 'an evaluation',
        h('span', { class: 'muted' }, timeElement(evaluation.created_at)),
      ),
    ),
    ...rows,
  ];
}

/** The table of `loadRoomEvaluations`' answer. */
export function roomEvaluationView({ checkpoint, rooms, byRoom, zeroShot, scenes }) {
  const newEvaluation = (room) => `#/new?kind=evaluate&checkpoint=${checkpoint.id}&scene=${room}`;
  const head = h(
    'thead',
    {},
    h(
      'tr',
      {},
      h('th', { scope: 'col', rowspan: 2 }, 'Room'),
      h('th', { scope: 'col', rowspan: 2 }, 'Trained there'),
      h('th', { scope: 'colgroup', colspan: 2, class: 'group-head' }, 'Trained goals'),
      h('th', { scope: 'colgroup', colspan: 2, class: 'group-head' }, 'Held-out goals'),
      h('th', { scope: 'colgroup', colspan: 2, class: 'group-head' }, 'Random walk, trained goals'),
      h('th', { scope: 'colgroup', colspan: 2, class: 'group-head' }, 'Random walk, held-out goals'),
      h('th', { scope: 'col', rowspan: 2 }, 'Evaluated by'),
    ),
    h('tr', {}, [0, 1, 2, 3].map(() => ['Success', 'SPL'].map((label) => h('th', { scope: 'col', class: 'num' }, label)))),
  );
  const body = h(
    'tbody',
    {},
    rooms.map((room) => roomRow({ key: room.key, name: room.name, known: true, evaluation: byRoom.get(room.key), scenes, newEvaluation })),
    zeroShot.map((key) => roomRow({ key, name: null, known: false, evaluation: byRoom.get(key), scenes, newEvaluation })),
  );
  return h(
    'div',
    { class: 'room-evaluations' },
    h(
      'p',
      { class: 'muted' },
      `Checkpoint ${shortId(checkpoint.id)}, from the newest evaluate job in each room. Held-out goals are those it never trained towards there; in a zero-shot room every goal is.`,
    ),
    h('div', { class: 'table-wrap' }, h('table', { class: 'eval-table rooms-table' }, h('caption', {}, 'Success and SPL per room'), head, body)),
  );
}
