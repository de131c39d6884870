// #/jobs/ID: a job's state, its live curves and, for an evaluation (or a checkpoint that has
// been evaluated), the per-goal results.

import { getJSON, followEvents, request, storedToken, ApiError } from '../api.js';
import {
  h,
  clear,
  shortId,
  fmtNumber,
  fmtPercent,
  fmtDuration,
  statusBadge,
  isActive,
  elapsedSeconds,
  remainingSeconds,
  errorBox,
  facts,
  timeElement,
  toast,
} from '../dom.js';
import { lineChart } from '../charts.js';
import { scenesById, sceneLink, goalList, cancelButton, syncCancelButton, KIND_LABELS } from '../common.js';
import { loadEvaluation, evaluationView } from '../evaluation.js';
import { loadRoomEvaluations, roomEvaluationView } from '../room-evaluations.js';
import { loadScratchComparisons, scratchComparisonView } from '../scratch-comparison.js';
import { comparable, comparisonControl, jobLabel } from '../job-comparison.js';

const METRICS = {
  episode_length: { title: 'Episode length' },
  success_rate: { title: 'Success rate', format: fmtPercent, range: [0, 1] },
  value_loss: { title: 'Value loss' },
  psi_loss: { title: 'ψ loss' },
  policy_loss: { title: 'Policy loss' },
  entropy: { title: 'Entropy' },
  fps: { title: 'Frames per second' },
  spl: { title: 'SPL', range: [0, 1] },
  episode_return: { title: 'Episode return' },
  autoencoder_loss: { title: 'Reconstruction loss' },
  forward_loss: { title: 'Forward-model loss' },
  inverse_loss: { title: 'Inverse-model loss' },
  reward_loss: { title: 'Reward loss' },
  learning_rate: { title: 'Learning rate' },
  lambda: { title: 'λ' },
  grad_norm: { title: 'Gradient norm' },
};

const PRIMARY = {
  train: ['episode_length', 'success_rate', 'value_loss', 'psi_loss', 'policy_loss', 'entropy', 'fps'],
  finetune: ['episode_length', 'success_rate', 'value_loss', 'psi_loss', 'policy_loss', 'entropy', 'fps'],
  baseline: ['episode_length', 'success_rate', 'value_loss', 'policy_loss', 'entropy', 'fps'],
  pretrain: ['autoencoder_loss', 'forward_loss', 'inverse_loss', 'reward_loss', 'fps'],
  evaluate: [],
};

// Counters, not curves.
const NOT_CHARTED = new Set(['episodes', 'updates', 'transitions', 'goal_arrivals']);

function valueOf(point, key) {
  if (key === 'fps') return point.frames_per_second;
  const value = point.metrics ? point.metrics[key] : undefined;
  return value === null || value === undefined ? NaN : Number(value);
}

async function downloadWeights(checkpoint) {
  try {
    const response = await request(`/checkpoints/${checkpoint}/weights`, { headers: { Accept: 'application/octet-stream' } });
    const url = URL.createObjectURL(await response.blob());
    const a = h('a', { href: url, download: `${checkpoint}.safetensors` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  } catch (error) {
    toast(error instanceof ApiError ? error.detail : error.message, 'error');
  }
}

function weightsLink(checkpoint) {
  if (!storedToken()) {
    return h('a', { class: 'button', href: `/checkpoints/${checkpoint}/weights`, download: `${checkpoint}.safetensors` }, 'Download weights');
  }
  return h('button', { type: 'button', class: 'button', onclick: () => downloadWeights(checkpoint) }, 'Download weights');
}

/**
 * A multi-room job's rooms, one row each: the scene (linked, by name), its goals and held-out
 * goals and, once training reports them, the success rate and SPL of its episodes there
 * (`success_rate@ID`, `spl@ID`). `update(metrics)` refills the figures from a newer report.
 */
function roomsTable(rooms, scenes) {
  const cells = rooms.map((room) => ({
    room,
    success: h('td', { class: 'num', dataset: { figure: 'success' } }, '—'),
    spl: h('td', { class: 'num', dataset: { figure: 'spl' } }, '—'),
  }));
  const head = h(
    'thead',
    {},
    h(
      'tr',
      {},
      ['Room', 'Goals', 'Held-out goals'].map((label) => h('th', { scope: 'col' }, label)),
      ['Success', 'SPL'].map((label) => h('th', { scope: 'col', class: 'num' }, label)),
    ),
  );
  const body = h(
    'tbody',
    {},
    cells.map(({ room, success, spl }) =>
      h(
        'tr',
        { class: 'job-room', dataset: { room: room.scene } },
        h('th', { scope: 'row' }, scenes.has(room.scene) ? sceneLink(room.scene, scenes) : h('a', { href: `#/scenes/${room.scene}` }, room.name || shortId(room.scene))),
        h('td', {}, goalList(room.goals)),
        h('td', {}, room.held_out_goals && room.held_out_goals.length ? room.held_out_goals.join(', ') : h('span', { class: 'muted' }, 'none')),
        success,
        spl,
      ),
    ),
  );
  const el = h('div', { class: 'table-wrap' }, h('table', { class: 'eval-table job-rooms' }, h('caption', {}, 'Success and SPL of the latest report’s episodes, room by room'), head, body));
  function update(metrics) {
    for (const { room, success, spl } of cells) {
      const figure = (name) => {
        const value = metrics && metrics[`${name}@${room.scene}`];
        return typeof value === 'number' ? value : null;
      };
      const s = figure('success_rate');
      const p = figure('spl');
      success.textContent = s === null ? '—' : fmtPercent(s);
      success.dataset.value = s === null ? '' : String(s);
      spl.textContent = p === null ? '—' : fmtNumber(p, 2);
      spl.dataset.value = p === null ? '' : String(p);
    }
  }
  return { el, update };
}

export async function render(root, ctx) {
  const [id] = ctx.params;
  let job = await getJSON(`/jobs/${encodeURIComponent(id)}`, { signal: ctx.signal });
  let scenes = await scenesById(ctx.signal);
  if (job.scene && !scenes.has(job.scene)) scenes = await scenesById(ctx.signal, true);
  const { points } = await getJSON(`/jobs/${job.id}/metrics`, { signal: ctx.signal });
  let series = points;
  ctx.setTitle(`${job.kind} job ${shortId(job.id)}`);

  const title = h('h1', {}, `${KIND_LABELS[job.kind] || job.kind} job `, h('span', { class: 'mono' }, shortId(job.id)));
  const badge = h('span');
  const cancel = cancelButton(job, (updated) => setJob(updated));
  const bar = h('progress', { max: 1, value: 0, 'aria-label': 'Progress' });
  const pct = h('span', { class: 'pct' });
  const factsBox = h('div');
  const errorArea = h('div');
  const actions = h('div', { class: 'actions-row' });
  const chartsBox = h('div', { class: 'charts' });
  const moreCharts = h('div', { class: 'charts' });
  const moreDetails = h('details', { class: 'more-charts', hidden: true }, h('summary', {}, 'More metrics'), moreCharts);
  const evaluationBox = h('section', { class: 'panel', hidden: true, 'aria-labelledby': 'evaluation-heading' });
  const roomsBox = h('section', { class: 'panel', hidden: true, 'aria-labelledby': 'rooms-heading' });
  const comparisonBox = h('section', { class: 'panel', hidden: true, 'aria-labelledby': 'comparison-heading' });
  const multiRoom = Boolean(job.scenes && job.scenes.length > 1);
  const jobRooms = multiRoom ? roomsTable(job.scenes, scenes) : null;
  // The job picked to compare with ({ job, name, points }), if any.
  let compared = null;
  const configBox = h('pre', { class: 'config' });

  const sections = [
    h('div', { class: 'page-head' }, h('div', {}, title, h('p', { class: 'breadcrumbs' }, h('a', { href: '#/jobs' }, '← All jobs'))), h('div', { class: 'toolbar' }, badge, cancel)),
    h('div', { class: 'panel progress-panel' }, h('div', { class: 'progress-line' }, bar, pct), factsBox, errorArea, actions),
  ];
  if (jobRooms) sections.push(h('section', { class: 'panel', 'aria-labelledby': 'job-rooms-heading' }, h('h2', { id: 'job-rooms-heading' }, 'Rooms'), jobRooms.el));
  if (job.kind !== 'evaluate') {
    // A second job's curves on the same charts, picked here.
    const picker = comparable(job.kind)
      ? comparisonControl({
          job,
          scenes,
          signal: ctx.signal,
          onChange(other) {
            compared = other;
            drawCharts();
          },
        }).el
      : null;
    sections.push(h('section', { class: 'panel', 'aria-labelledby': 'curves-heading' }, h('h2', { id: 'curves-heading' }, 'Curves'), picker, chartsBox, moreDetails));
  }
  if (job.kind === 'pretrain') {
    sections.push(
      h(
        'section',
        { class: 'panel', 'aria-labelledby': 'recon-heading' },
        h('h2', { id: 'recon-heading' }, 'Reconstructions'),
        h('p', { class: 'muted' }, 'This server does not serve the autoencoder’s reconstructions, so only the pretraining losses are shown above.'),
      ),
    );
  }
  sections.push(comparisonBox, roomsBox, evaluationBox);
  sections.push(h('details', { class: 'panel' }, h('summary', {}, 'Configuration'), configBox));
  clear(root).append(...sections);

  // Curves.
  const charts = new Map();
  const primary = PRIMARY[job.kind] || [];
  function ensureChart(key, parent) {
    if (charts.has(key)) return charts.get(key);
    const spec = METRICS[key] || { title: key.replace(/_/g, ' ') };
    const chart = lineChart({ title: spec.title, key, format: spec.format, fixedRange: spec.range, xLabel: job.kind === 'pretrain' ? 'transitions / updates' : 'steps' });
    parent.append(chart.el);
    charts.set(key, chart);
    return chart;
  }
  function drawCharts() {
    if (job.kind === 'evaluate') return;
    for (const key of primary) ensureChart(key, chartsBox);
    const extra = new Set();
    for (const p of series) for (const [k, v] of Object.entries(p.metrics || {})) if (typeof v === 'number' && !NOT_CHARTED.has(k) && !primary.includes(k)) extra.add(k);
    for (const key of [...extra].sort()) ensureChart(key, moreCharts);
    moreDetails.hidden = extra.size === 0;
    for (const [key, chart] of charts) {
      const own = series.map((p) => [p.step, valueOf(p, key)]);
      if (!compared) chart.update(own);
      else {
        const theirs = compared.points.map((p) => [p.step, valueOf(p, key)]);
        // A legend names the other job even where it has no such curve, and says so.
        const name = theirs.some(([, v]) => Number.isFinite(v)) ? compared.name : `${compared.name}: not reported`;
        chart.compare([{ name: `this job, ${jobLabel(job)}`, points: own }, { name, points: theirs }]);
      }
    }
    if (comparison) comparison.redraw(series);
  }

  // A finetune into a room new to its checkpoint: its curve there beside a from-scratch run's.
  let comparison = null;
  async function showComparison() {
    try {
      const comparisons = await loadScratchComparisons(job, ctx.signal);
      if (!comparisons.length) return;
      comparison = scratchComparisonView({ job, comparisons, scenes });
      clear(comparisonBox).append(h('h2', { id: 'comparison-heading' }, 'Against training from scratch'), comparison.el);
      comparisonBox.hidden = false;
      comparison.redraw(series);
    } catch (error) {
      if (ctx.signal.aborted) return;
      clear(comparisonBox).append(h('h2', { id: 'comparison-heading' }, 'Against training from scratch'), errorBox(error));
      comparisonBox.hidden = false;
    }
  }

  // A checkpoint of several rooms (this job's, or the one this evaluation ran): each room's
  // figures from the evaluate jobs run on it.
  async function showRoomEvaluations() {
    const checkpointId = job.kind === 'evaluate' ? job.checkpoint : job.output_checkpoint;
    if (!checkpointId || job.kind === 'pretrain') return;
    if (job.kind !== 'evaluate' && job.status !== 'succeeded' && !(job.status === 'cancelled' && job.checkpoint_step)) return;
    try {
      const loaded = await loadRoomEvaluations(checkpointId, ctx.signal);
      if (loaded.rooms.length < 2) return;
      clear(roomsBox).append(h('h2', { id: 'rooms-heading' }, 'Evaluation per room'), roomEvaluationView({ ...loaded, scenes }));
      roomsBox.hidden = false;
    } catch (error) {
      if (ctx.signal.aborted) return;
      clear(roomsBox).append(h('h2', { id: 'rooms-heading' }, 'Evaluation per room'), errorBox(error));
      roomsBox.hidden = false;
    }
  }

  const live = {
    fps: h('span'),
    elapsed: h('span'),
    remaining: h('span'),
    checkpointStep: h('span'),
    started: h('span'),
    finished: h('span'),
    attempts: h('span'),
  };
  factsBox.append(
    facts([
      ...(multiRoom
        ? [['Rooms', `${job.scenes.length}, in the table below`]]
        : [
            ['Scene', sceneLink(job.scene, scenes)],
            ['Goals', goalList(job.goals)],
          ]),
      [job.kind === 'evaluate' ? 'Checkpoint' : 'Starts from', job.checkpoint ? h('span', { class: 'mono' }, shortId(job.checkpoint)) : 'scratch'],
      ['Writes', job.output_checkpoint ? h('span', { class: 'mono' }, shortId(job.output_checkpoint)) : job.kind === 'evaluate' ? 'an evaluation' : '—'],
      ['Preset', job.preset || 'none'],
      ['Frames/s', live.fps],
      ['Expected', job.expected_seconds == null ? 'not measured on this server' : fmtDuration(job.expected_seconds)],
      ['Elapsed', live.elapsed],
      ['Remaining', live.remaining],
      ['Last checkpoint', live.checkpointStep],
      ['Created', timeElement(job.created_at)],
      ['Started', live.started],
      ['Finished', live.finished],
      ['Attempts', live.attempts],
    ]),
  );

  function tick() {
    const now = Date.now();
    live.elapsed.textContent = fmtDuration(elapsedSeconds(job, now));
    live.remaining.textContent = fmtDuration(remainingSeconds(job, now));
  }

  let paintedStatus = null;
  function paint() {
    bar.value = job.progress || 0;
    const unit = job.kind === 'evaluate' ? 'episode' : 'step';
    if (job.kind === 'capture') {
      // A capture build says what it is doing instead of counting steps.
      const message = job.metrics && typeof job.metrics.message === 'string' ? job.metrics.message : '';
      pct.textContent = message ? `${fmtPercent(job.progress)} · ${message}` : fmtPercent(job.progress);
    } else {
      pct.textContent = job.step > job.total_steps
        ? `${fmtPercent(job.progress)} · ${fmtNumber(job.step)} ${unit}s`
        : `${fmtPercent(job.progress)} · ${unit} ${fmtNumber(job.step)} of ${fmtNumber(job.total_steps)}`;
    }
    live.fps.textContent = job.frames_per_second > 0 ? fmtNumber(job.frames_per_second) : '—';
    live.checkpointStep.textContent = job.checkpoint_step == null ? '—' : `step ${fmtNumber(job.checkpoint_step)}`;
    clear(live.started).append(timeElement(job.started_at));
    clear(live.finished).append(timeElement(job.finished_at));
    live.attempts.textContent = String(job.attempts);
    if (jobRooms) jobRooms.update(job.metrics);
    tick();
    syncCancelButton(cancel, job);
    const statusKey = `${job.status}/${job.cancel_requested}/${job.error}`;
    if (statusKey === paintedStatus) return;
    paintedStatus = statusKey;
    badge.dataset.status = job.status;
    clear(badge).append(statusBadge(job.status, job.cancel_requested && isActive(job) ? 'stopping' : job.status));
    clear(errorArea);
    if (job.error) errorArea.append(errorBox({ detail: job.error }, job.status === 'failed' ? 'Failed' : 'Note'));
    clear(actions);
    const out = job.output_checkpoint;
    if (job.kind === 'capture' && job.status === 'succeeded' && job.output_scene) {
      actions.append(h('a', { class: 'button primary', href: `#/scenes/${job.output_scene}` }, 'Open the built scene'));
    }
    if (job.status === 'succeeded' || (job.status === 'cancelled' && out && job.checkpoint_step)) {
      if (job.kind === 'pretrain' && out) {
        actions.append(
          h('a', { class: 'button', href: `#/new?kind=train&checkpoint=${out}` }, 'Train HAUSR from it'),
          h('a', { class: 'button', href: `#/new?kind=baseline&checkpoint=${out}` }, 'Train the baseline from it'),
        );
      } else if (job.kind !== 'evaluate' && out) {
        actions.append(
          h('a', { class: 'button primary', href: `#/new?kind=evaluate&checkpoint=${out}` }, 'Evaluate this checkpoint'),
          h('a', { class: 'button', href: `#/new?kind=finetune&checkpoint=${out}` }, 'Finetune on new goals'),
        );
      }
      if (out && job.kind !== 'evaluate') actions.append(weightsLink(out));
    }
    configBox.textContent = JSON.stringify(job.config, null, 2);
  }

  function setJob(updated) {
    const wasActive = isActive(job);
    job = { ...job, ...updated };
    paint();
    if (wasActive && !isActive(job)) finished();
  }

  async function showEvaluation() {
    const checkpointId = job.kind === 'evaluate' ? job.checkpoint : job.output_checkpoint;
    if (!checkpointId || (job.kind === 'evaluate' && job.status !== 'succeeded')) return;
    try {
      const loaded = await loadEvaluation({ sceneId: job.scene, checkpointId, known: job.kind === 'evaluate', signal: ctx.signal });
      if (!loaded) return;
      clear(evaluationBox).append(h('h2', { id: 'evaluation-heading' }, job.kind === 'evaluate' ? 'Per-goal success and SPL' : 'Evaluation of this checkpoint'));
      if (job.kind === 'evaluate' && loaded.evaluation.job && loaded.evaluation.job !== job.id) {
        evaluationBox.append(h('p', { class: 'note' }, 'The checkpoint has been evaluated again since; this is its latest evaluation, from job ', h('a', { href: `#/jobs/${loaded.evaluation.job}` }, shortId(loaded.evaluation.job)), '.'));
      }
      evaluationBox.append(evaluationView({ ...loaded, scenes }));
      evaluationBox.hidden = false;
    } catch (error) {
      if (ctx.signal.aborted) return;
      clear(evaluationBox).append(h('h2', { id: 'evaluation-heading' }, 'Evaluation'), errorBox(error));
      evaluationBox.hidden = false;
    }
  }

  if (job.kind === 'evaluate' && job.status !== 'succeeded') {
    clear(evaluationBox).append(
      h('h2', { id: 'evaluation-heading' }, 'Per-goal success and SPL'),
      h('p', { class: 'muted' }, isActive(job) ? 'The per-goal results appear here when the evaluation ends.' : 'This evaluation did not finish, so there are no results.'),
    );
    evaluationBox.hidden = false;
  }

  async function finished() {
    try {
      const fresh = await getJSON(`/jobs/${job.id}/metrics`, { signal: ctx.signal });
      series = fresh.points;
      drawCharts();
    } catch {
      // The live points stay.
    }
    showEvaluation();
    showRoomEvaluations();
  }

  function follow() {
    followEvents(`/jobs/${job.id}/events`, {
      signal: ctx.signal,
      onEvent(name, event) {
        if (name === 'status') setJob(event.job);
        else if (name === 'progress') {
          const point = { step: event.step, total_steps: event.total_steps, frames_per_second: event.frames_per_second, metrics: event.metrics };
          // A resumed job reports from its checkpoint on again.
          series = series.filter((p) => p.step < event.step).concat([point]);
          drawCharts();
          setJob({ step: event.step, total_steps: event.total_steps, progress: event.progress, frames_per_second: event.frames_per_second, metrics: event.metrics });
        } else if (name === 'checkpoint') setJob({ checkpoint_step: event.step });
      },
      async onEnd() {
        // The server ended the stream: the job is over, or the server is stopping.
        try {
          const fresh = await getJSON(`/jobs/${job.id}`, { signal: ctx.signal });
          setJob(fresh);
          if (isActive(fresh)) setTimeout(() => !ctx.signal.aborted && follow(), 2000);
        } catch {
          // Leave the page as it is.
        }
      },
    });
  }

  paint();
  drawCharts();
  showComparison();
  if (isActive(job)) follow();
  else {
    showEvaluation();
    showRoomEvaluations();
  }

  const clock = setInterval(() => {
    if (isActive(job)) tick();
  }, 1000);
  ctx.signal.addEventListener('abort', () => clearInterval(clock));
}
