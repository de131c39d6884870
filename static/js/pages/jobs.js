// #/jobs: every job, newest first, kept live. Running and queued jobs are followed through
// their event streams (a few at a time: the browser allows six connections to a server), and
// the list is re-read every few seconds for new jobs and for the ones not followed.

import { getJSON, followEvents } from '../api.js';
import {
  h,
  clear,
  fill,
  shortId,
  fmtNumber,
  fmtPercent,
  fmtDuration,
  statusBadge,
  isActive,
  elapsedSeconds,
  remainingSeconds,
  errorBox,
  timeElement,
} from '../dom.js';
import { scenesById, sceneLink, goalList, cancelButton, syncCancelButton } from '../common.js';

const MAX_STREAMS = 3;
const POLL_MS = 4000;

export async function render(root, ctx) {
  ctx.setTitle('Jobs');
  const filter = ctx.query.get('status') || 'all';
  const status = h('p', { class: 'muted live-status', 'aria-live': 'polite' });
  const filterSelect = h(
    'select',
    { id: 'job-filter', name: 'filter' },
    [
      ['all', 'All jobs'],
      ['active', 'Queued and running'],
      ['succeeded', 'Succeeded'],
      ['failed', 'Failed'],
      ['cancelled', 'Cancelled'],
    ].map(([value, label]) => h('option', { value, selected: value === filter }, label)),
  );
  filterSelect.addEventListener('change', () => {
    location.hash = filterSelect.value === 'all' ? '#/jobs' : `#/jobs?status=${filterSelect.value}`;
  });
  const tbody = h('tbody');
  const table = h(
    'table',
    { class: 'jobs-table' },
    h(
      'thead',
      {},
      h(
        'tr',
        {},
        ['Job', 'Scene', 'Goals', 'Status', 'Progress', 'Frames/s', 'Elapsed', 'Remaining', ''].map((label) =>
          h('th', { scope: 'col' }, label || h('span', { class: 'visually-hidden' }, 'Actions')),
        ),
      ),
    ),
    tbody,
  );
  const empty = h(
    'div',
    { class: 'empty', hidden: true },
    h('p', {}, 'No jobs here yet.'),
    h('a', { class: 'button primary', href: '#/new' }, 'Start work'),
  );
  const problems = h('div');
  clear(root).append(
    h(
      'div',
      { class: 'page-head' },
      h('h1', {}, 'Jobs'),
      h(
        'div',
        { class: 'toolbar' },
        h('label', { for: 'job-filter', class: 'inline-label' }, 'Show'),
        filterSelect,
        h('a', { class: 'button primary', href: '#/new' }, 'Start work'),
      ),
    ),
    problems,
    h('div', { class: 'table-wrap' }, table),
    empty,
    status,
  );

  const rows = new Map();
  const streams = new Map();
  let scenes = await scenesById(ctx.signal, true);

  const matchesFilter = (job) =>
    filter === 'all' || (filter === 'active' ? isActive(job) : job.status === filter);

  function makeRow(job) {
    const cells = {
      kind: h('td', { 'data-label': 'Job' }),
      scene: h('td', { 'data-label': 'Scene' }),
      goals: h('td', { 'data-label': 'Goals' }),
      status: h('td', { 'data-label': 'Status' }),
      progress: h('td', { 'data-label': 'Progress', class: 'progress-cell' }),
      fps: h('td', { 'data-label': 'Frames/s', class: 'num' }),
      elapsed: h('td', { 'data-label': 'Elapsed', class: 'num' }),
      remaining: h('td', { 'data-label': 'Remaining', class: 'num' }),
      actions: h('td', { class: 'actions' }),
    };
    const bar = h('progress', { max: 1, value: 0 });
    const pct = h('span', { class: 'pct' });
    cells.progress.append(bar, pct);
    const row = { job, cells, bar, pct, tr: h('tr', { dataset: { jobId: job.id } }, Object.values(cells)) };
    row.cancel = cancelButton(job, (updated) => update(updated), { compact: true });
    cells.actions.append(row.cancel);
    return row;
  }

  function paint(row) {
    const { job, cells } = row;
    row.tr.dataset.status = job.status;
    row.tr.dataset.step = String(job.step);
    if (!row.painted) {
      row.painted = true;
      cells.kind.append(
        h('a', { href: `#/jobs/${job.id}`, class: 'job-link' }, h('strong', {}, job.kind), ' ', h('span', { class: 'mono muted' }, shortId(job.id))),
        h('div', { class: 'sub muted' }, timeElement(job.created_at)),
      );
      cells.goals.append(goalList(job.goals));
    }
    const sceneKey = `${job.scene}/${scenes.has(job.scene)}`;
    if (row.sceneKey !== sceneKey) {
      row.sceneKey = sceneKey;
      clear(cells.scene).append(sceneLink(job.scene, scenes));
    }
    const statusKey = `${job.status}/${job.cancel_requested}/${job.error}`;
    if (row.statusKey !== statusKey) {
      row.statusKey = statusKey;
      fill(
        cells.status,
        statusBadge(job.status, job.cancel_requested && isActive(job) ? 'stopping' : job.status),
        job.error ? h('div', { class: 'sub error-text', title: job.error }, job.error.length > 80 ? `${job.error.slice(0, 80)}…` : job.error) : null,
      );
    }
    row.bar.value = job.progress || 0;
    row.bar.setAttribute('aria-label', `Progress of the ${job.kind} job ${shortId(job.id)}`);
    row.pct.textContent = job.step > job.total_steps
      ? `${fmtPercent(job.progress)} · ${fmtNumber(job.step)}`
      : `${fmtPercent(job.progress)} · ${fmtNumber(job.step)} / ${fmtNumber(job.total_steps)}`;
    cells.fps.textContent = job.status === 'running' || job.frames_per_second ? fmtNumber(job.frames_per_second, 3) : '—';
    syncCancelButton(row.cancel, job);
    tick(row);
  }

  function tick(row) {
    const now = Date.now();
    row.cells.elapsed.textContent = fmtDuration(elapsedSeconds(row.job, now));
    row.cells.remaining.textContent = fmtDuration(remainingSeconds(row.job, now));
  }

  function update(job) {
    const row = rows.get(job.id);
    if (!row) return;
    const statusBefore = row.job.status;
    row.job = { ...row.job, ...job };
    paint(row);
    if (row.job.status !== statusBefore) summarize();
  }

  function follow(job) {
    if (streams.has(job.id) || streams.size >= MAX_STREAMS) return;
    const controller = new AbortController();
    ctx.signal.addEventListener('abort', () => controller.abort());
    streams.set(job.id, controller);
    followEvents(`/jobs/${job.id}/events`, {
      signal: controller.signal,
      onEvent(name, event) {
        if (name === 'status') update(event.job);
        else if (name === 'progress') {
          update({
            id: event.job,
            step: event.step,
            total_steps: event.total_steps,
            progress: event.progress,
            frames_per_second: event.frames_per_second,
            metrics: event.metrics,
          });
        } else if (name === 'checkpoint') update({ id: event.job, checkpoint_step: event.step });
      },
      onEnd() {
        streams.delete(job.id);
      },
      onError() {
        streams.delete(job.id);
      },
    });
  }

  function place(jobs) {
    const shown = jobs.filter(matchesFilter);
    const wanted = new Set(shown.map((j) => j.id));
    for (const [id, row] of rows) {
      if (!wanted.has(id)) {
        row.tr.remove();
        rows.delete(id);
        streams.get(id)?.abort();
        streams.delete(id);
      }
    }
    shown.forEach((job, index) => {
      let row = rows.get(job.id);
      if (!row) {
        row = makeRow(job);
        rows.set(job.id, row);
        paint(row);
      } else if (!streams.has(job.id) || !isActive(job)) {
        // Followed jobs get fresher news from their stream; the rest from the list.
        row.job = job;
        paint(row);
      }
      if (tbody.children[index] !== row.tr) tbody.insertBefore(row.tr, tbody.children[index] || null);
    });
    empty.hidden = shown.length > 0;
    table.hidden = shown.length === 0;
    const running = shown.filter((j) => j.status === 'running');
    const queued = shown.filter((j) => j.status === 'queued');
    for (const job of [...running, ...queued]) follow(job);
    summarize();
  }

  function summarize() {
    const jobs = [...rows.values()].map((row) => row.job);
    const running = jobs.filter((j) => j.status === 'running').length;
    const queued = jobs.filter((j) => j.status === 'queued').length;
    status.textContent = `${jobs.length} job${jobs.length === 1 ? '' : 's'} shown; ${running} running, ${queued} queued. Updated live.`;
  }

  async function refresh() {
    const query = filter === 'all' || filter === 'active' ? '' : `&status=${filter}`;
    const { jobs } = await getJSON(`/jobs?limit=200${query}`, { signal: ctx.signal });
    if (jobs.some((j) => j.scene && !scenes.has(j.scene))) scenes = await scenesById(ctx.signal, true);
    place(jobs);
    clear(problems);
  }

  await refresh();
  const poll = setInterval(() => {
    refresh().catch((error) => {
      if (ctx.signal.aborted) return;
      clear(problems).append(errorBox(error, 'Could not refresh the list'));
    });
  }, POLL_MS);
  const clock = setInterval(() => {
    for (const row of rows.values()) if (isActive(row.job)) tick(row);
  }, 1000);
  ctx.signal.addEventListener('abort', () => {
    clearInterval(poll);
    clearInterval(clock);
  });
}
