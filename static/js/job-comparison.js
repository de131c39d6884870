// Another job's curves drawn over this one's: a picker of the jobs whose metrics are this
// job's (training jobs of either method with each other, pretraining with pretraining), and a
// button that takes the second job off again.

import { getJSON } from './api.js';
import { h, fill, shortId } from './dom.js';
import { KIND_LABELS } from './common.js';

// Kinds whose curves can share a chart; a job compares only with its own family.
const FAMILIES = { train: 'policy', baseline: 'policy', finetune: 'policy', pretrain: 'pretrain' };

/** Whether a job of `kind` has curves another job's can be drawn beside. */
export function comparable(kind) {
  return kind in FAMILIES;
}

/** A job as a legend names it: its kind and short id. */
export function jobLabel(job) {
  return `${KIND_LABELS[job.kind] || job.kind} ${shortId(job.id)}`;
}

function where(job, scenes) {
  if (job.scenes && job.scenes.length > 1) return `${job.scenes.length} rooms`;
  const scene = job.scene && scenes.get(job.scene);
  return scene ? scene.name : shortId(job.scene);
}

/**
 * The picker. `onChange({ job, name, points })` gets the chosen job and its metric history,
 * or null when the comparison is taken off.
 */
export function comparisonControl({ job, scenes, signal, onChange }) {
  const select = h('select', { id: 'compare-job', name: 'compare', disabled: true }, h('option', { value: '' }, 'loading the jobs…'));
  const remove = h('button', { type: 'button', class: 'button', id: 'compare-remove', hidden: true }, 'Stop comparing');
  const status = h('span', { class: 'compare-status', role: 'status' });
  const el = h('div', { class: 'compare-control' }, h('label', { for: 'compare-job' }, 'Compare with'), select, remove, status);
  let candidates = new Map();
  // Each pick is numbered, so that a slow answer to an earlier pick cannot replace a later one.
  let picks = 0;

  function say(text, isError = false) {
    status.textContent = text;
    status.classList.toggle('error-text', isError);
  }

  async function load() {
    try {
      const { jobs } = await getJSON('/jobs?limit=1000', { signal });
      // A queued job has no curve yet.
      const others = jobs.filter((j) => j.id !== job.id && FAMILIES[j.kind] === FAMILIES[job.kind] && j.status !== 'queued');
      candidates = new Map(others.map((j) => [j.id, j]));
      fill(
        select,
        h('option', { value: '' }, others.length ? 'no other job' : 'no other job of this kind has curves'),
        others.map((j) => h('option', { value: j.id }, `${jobLabel(j)} · ${where(j, scenes)} · ${j.status}`)),
      );
      select.disabled = others.length === 0;
    } catch (error) {
      if (signal.aborted) return;
      fill(select, h('option', { value: '' }, 'no jobs listed'));
      say(`The jobs to compare with could not be listed: ${error.detail || error.message}`, true);
    }
  }

  select.addEventListener('change', async () => {
    const pick = (picks += 1);
    const other = candidates.get(select.value);
    if (!other) {
      remove.hidden = true;
      say('');
      onChange(null);
      return;
    }
    say(`Loading the curves of ${jobLabel(other)}…`);
    try {
      const { points } = await getJSON(`/jobs/${other.id}/metrics`, { signal });
      if (pick !== picks) return;
      remove.hidden = false;
      // A running job's curve is its points so far; picking it afresh fetches the newer ones.
      const state = other.status === 'running' ? 'running: its points so far' : other.status;
      say(points.length ? `Drawn beside this job: ${jobLabel(other)} (${state}).` : `${jobLabel(other)} has reported no points yet.`);
      onChange({ job: other, name: jobLabel(other), points });
    } catch (error) {
      if (signal.aborted || pick !== picks) return;
      say(`The curves of ${jobLabel(other)} could not be loaded: ${error.detail || error.message}`, true);
    }
  });
  remove.addEventListener('click', () => {
    select.value = '';
    select.dispatchEvent(new Event('change'));
    select.focus();
  });

  load();
  return { el };
}
