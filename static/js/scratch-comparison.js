// A finetune into a room its checkpoint never saw, beside the newest from-scratch run in that
// room: a train or baseline job there, whose policy started from nothing (its start is a
// pretrain checkpoint, which holds no policy). Both curves are the room's own figures
// (`success_rate@ROOM`, `spl@ROOM`) against the frames each job trained.

import { getJSON } from './api.js';
import { h, fmtPercent, shortId } from './dom.js';
import { lineChart } from './charts.js';
import { sceneLink, KIND_LABELS } from './common.js';

const FIGURES = [
  { name: 'success_rate', title: 'Success rate', format: fmtPercent },
  { name: 'spl', title: 'SPL' },
];

const FROM_SCRATCH = new Set(['train', 'baseline']);

/** The rooms `job` (a finetune) trains in that its checkpoint does not know. */
async function newRooms(job, signal) {
  if (job.kind !== 'finetune' || !job.checkpoint) return [];
  const parent = await getJSON(`/checkpoints/${job.checkpoint}`, { signal });
  const known = new Set((parent.scenes || []).map((r) => r.key));
  if (parent.scene) known.add(parent.scene);
  return (job.scenes || []).map((r) => r.scene).filter((room) => !known.has(room));
}

// A job in these states has a curve to show (a failed one's may stop anywhere).
const HAS_CURVE = new Set(['running', 'succeeded', 'cancelled']);

/** The newest train or baseline job in `room` with a curve, else null. */
async function newestFromScratch(room, signal) {
  const { jobs } = await getJSON(`/jobs?scene=${room}&limit=1000`, { signal });
  return jobs.find((j) => FROM_SCRATCH.has(j.kind) && HAS_CURVE.has(j.status) && (j.scenes || []).some((r) => r.scene === room)) || null;
}

/**
 * A job's curve of `name` in `room`: its per-room figure, else (`onlyRoom`: the job trained
 * there alone, before jobs reported per room) its overall one.
 */
function roomSeries(points, room, name, onlyRoom) {
  const key = `${name}@${room}`;
  const perRoom = points.some((p) => p.metrics && typeof p.metrics[key] === 'number');
  const pick = perRoom ? key : onlyRoom ? name : null;
  if (!pick) return [];
  return points.map((p) => [p.step, p.metrics && typeof p.metrics[pick] === 'number' ? p.metrics[pick] : NaN]);
}

/**
 * For each room new to the finetune's checkpoint: { room, scratch, scratchPoints } with the
 * newest from-scratch job there (null when the store has none) and its metric history.
 */
export async function loadScratchComparisons(job, signal) {
  const rooms = await newRooms(job, signal);
  return Promise.all(
    rooms.map(async (room) => {
      const scratch = await newestFromScratch(room, signal);
      const scratchPoints = scratch ? (await getJSON(`/jobs/${scratch.id}/metrics`, { signal })).points : [];
      return { room, scratch, scratchPoints };
    }),
  );
}

/**
 * The comparison panel's content; `redraw(points)` redraws it with the finetune's latest
 * metric history (it is called on every progress event of a running finetune).
 */
export function scratchComparisonView({ job, comparisons, scenes }) {
  const box = h('div', { class: 'scratch-comparisons' });
  const charts = [];
  for (const { room, scratch, scratchPoints } of comparisons) {
    const section = h('div', { class: 'scratch-comparison', dataset: { room } });
    const heading = h('h3', {}, 'In room ', sceneLink(room, scenes), ', new to the checkpoint');
    if (!scratch) {
      section.append(heading, h('p', { class: 'muted' }, 'No train or baseline job has run in this room, so there is no from-scratch curve to compare with.'));
      box.append(section);
      continue;
    }
    const name = `${KIND_LABELS[scratch.kind] || scratch.kind} ${shortId(scratch.id)}, from scratch`;
    section.append(
      heading,
      h(
        'p',
        { class: 'muted' },
        'Beside the newest from-scratch run in this room: ',
        h('a', { href: `#/jobs/${scratch.id}`, class: 'scratch-job', dataset: { job: scratch.id } }, `${scratch.kind} job ${shortId(scratch.id)}`),
        ` (${scratch.status}). Frames are each job's own training frames: the scratch run's pretraining and the finetune's adaptation to the room's views came before them.`,
      ),
    );
    const row = h('div', { class: 'charts' });
    for (const figure of FIGURES) {
      const chart = lineChart({ title: figure.title, key: `${figure.name}@${room}`, format: figure.format, fixedRange: [0, 1], xLabel: 'frames' });
      row.append(chart.el);
      charts.push({ chart, figure, room, scratch, scratchPoints, name });
    }
    section.append(row);
    box.append(section);
  }
  function redraw(points) {
    for (const { chart, figure, room, scratch, scratchPoints, name } of charts) {
      chart.compare([
        // A finetune also rehearses its checkpoint's rooms, so only its per-room figure is this room's.
        { name: `this finetune ${shortId(job.id)}`, points: roomSeries(points, room, figure.name, false) },
        { name, points: roomSeries(scratchPoints, room, figure.name, (scratch.scenes || []).length <= 1) },
      ]);
    }
  }
  return { el: box, redraw, empty: comparisons.length === 0 };
}
