// Pieces the pages share: scene names, cancelling a job, goal lists.

import { getJSON, request, ApiError } from './api.js';
import { h, toast, shortId } from './dom.js';

let sceneCache = null;

/** Map of scene id → scene record (fetched once per page load, refreshed on demand). */
export async function scenesById(signal, refresh = false) {
  if (!sceneCache || refresh) {
    const { scenes } = await getJSON('/scenes', { signal });
    sceneCache = new Map(scenes.map((scene) => [scene.id, scene]));
  }
  return sceneCache;
}

export function forgetScenes() {
  sceneCache = null;
}

export function sceneLink(sceneId, scenes) {
  if (!sceneId) return h('span', { class: 'muted' }, 'deleted');
  const scene = scenes && scenes.get(sceneId);
  return h('a', { href: `#/scenes/${sceneId}` }, scene ? scene.name : shortId(sceneId));
}

export function goalList(goals) {
  if (!goals || !goals.length) return h('span', { class: 'muted' }, 'none');
  const shown = goals.slice(0, 8).join(', ');
  return h('span', { class: 'goals', title: goals.join(', ') }, goals.length > 8 ? `${shown}, … (${goals.length})` : shown);
}

export const KIND_LABELS = {
  pretrain: 'Pretrain',
  train: 'Train (HAUSR)',
  baseline: 'Baseline (A3C)',
  finetune: 'Finetune',
  evaluate: 'Evaluate',
};

/** Asks the API to cancel; returns the job as it now is, or null when refused. */
export async function cancelJob(job) {
  try {
    const response = await request(`/jobs/${job.id}/cancel`, { method: 'POST' });
    const updated = await response.json();
    toast(
      response.status === 202
        ? `Asked the ${job.kind} job ${shortId(job.id)} to stop; it checkpoints first.`
        : `Cancelled the ${job.kind} job ${shortId(job.id)}.`,
    );
    return updated;
  } catch (error) {
    toast(error instanceof ApiError ? error.detail : `Cancelling failed: ${error.message}`, 'error');
    return null;
  }
}

export function cancelButton(job, onUpdated, { compact = false } = {}) {
  const button = h(
    'button',
    {
      type: 'button',
      class: `button danger ${compact ? 'small' : ''}`,
      'aria-label': `Cancel the ${job.kind} job ${shortId(job.id)}`,
      dataset: { action: 'cancel' },
    },
    'Cancel',
  );
  button.addEventListener('click', async () => {
    button.disabled = true;
    const updated = await cancelJob(job);
    if (updated) onUpdated(updated);
    else button.disabled = false;
  });
  return button;
}

/** Whether a cancel button applies, and its state, for a job. */
export function syncCancelButton(button, job) {
  const active = job.status === 'queued' || job.status === 'running';
  button.hidden = !active;
  button.disabled = !active || job.cancel_requested;
  button.textContent = job.cancel_requested && active ? 'Stopping…' : 'Cancel';
}
